"""Wall and CPU time of one enhancer stage at its default settings.

    python benchmarks/stage_speed.py ENHANCER [--distort D] [--convention C] [--objects a,b,...] [--threads N]
        [--json OUT]

ENHANCER: a registered enhancer name (``appearance``, ``fidelity``, ...). Inputs: the simulated
backbone's states (its defaults, ~50k faces, InstantMesh's 6 views of 320 px; ``--distort``
overrides ``backbone.distort``, ``--convention`` its camera layout, e.g. ``lgm``: 4 views of 256 px and an
absolute azimuth, which ``camera_search`` then searches) of five GSO objects of ``shared/gso`` (or ``--objects``; the bundled
lion is one of them). The states carry no input camera, so ``fidelity`` runs its camera search
inside and is timed with it. One warm-up call first: numba's cache load and torch.optim's first
import are one-off costs of a process. Per object, the stage's wall and CPU time (all threads) and
the face count; the JSON (default ``benchmarks/results/<ENHANCER>.json``) holds the medians and the
rows.
"""
from __future__ import annotations

from fancy123.runtime import tune_process

tune_process()  # the CLIs' OpenMP wait policy and allocator setting (fancy123/runtime.py), before torch loads

import argparse
import copy
import json
import os
import statistics
import time
from pathlib import Path

import torch
from fancy123 import paths
from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.registry import build_registry

OBJECTS = ["My_First_Rolling_Lion", "Cole_Hardware_Mug_Classic_Blue", "Black_Elderberry_Syrup_54_oz_Gaia_Herbs",
           "Little_Big_Planet_3_Plush_Edition", "Threshold_Porcelain_Teapot_White"]


def object_dir(name: str) -> Path:
    """The GSO folder of ``name``: ``shared/gso``, or the bundled copy of the lion."""
    root = paths.gso_root()
    if root is not None and (root / name).is_dir():
        return root / name
    if name == paths.EXAMPLE_OBJECT.name:
        return paths.EXAMPLE_OBJECT
    raise SystemExit(f"object {name!r} not found under {root} (shared/gso)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("enhancer", help="registered enhancer name")
    ap.add_argument("--distort", type=float, default=None, help="backbone.distort (default: the backbone's)")
    ap.add_argument("--convention", default=None, help="backbone.convention (default: the backbone's)")
    ap.add_argument("--objects", default=",".join(OBJECTS))
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--json", type=Path, default=None, help="output (default benchmarks/results/<enhancer>.json)")
    args = ap.parse_args()
    stage = build_registry().get("enhancer", args.enhancer).obj
    backbone = {} if args.distort is None else {"distort": args.distort}
    if args.convention is not None:
        backbone["convention"] = args.convention
    ctx = StageContext(progress=False)
    rows = []
    for i, name in enumerate(args.objects.split(",")):
        state = simulated_backbone(SimulatedBackboneConfig(object=str(object_dir(name)), **backbone), ctx).state
        if i == 0:
            stage(copy.deepcopy(state), None, ctx)  # warm-up
        if args.threads:  # set after the first render: numba's kernels reset torch's count on first use
            torch.set_num_threads(args.threads)
        t, c = time.perf_counter(), time.process_time()
        stage(copy.deepcopy(state), None, ctx)
        rows.append({"object": name, "faces": state.mesh.num_faces, "seconds": time.perf_counter() - t,
                     "cpu_seconds": time.process_time() - c})
        print(rows[-1], flush=True)
    out = {"enhancer": args.enhancer, "backbone": backbone, "threads": torch.get_num_threads(), "torch": torch.__version__, "cores": os.cpu_count(),
           "median_seconds": statistics.median(r["seconds"] for r in rows),
           "median_cpu_seconds": statistics.median(r["cpu_seconds"] for r in rows), "rows": rows}
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}))
    path = args.json or paths.REPO_ROOT / "benchmarks" / "results" / f"{args.enhancer}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
