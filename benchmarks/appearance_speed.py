"""Wall and CPU time of the ``appearance`` stage at default settings (simulated backbone
states, ~50k faces, InstantMesh's 6 views of 320 px), one warm-up call first (numba
compilation and torch.optim's first import are one-off costs of a process).
On a shared, loaded 2-core machine use ``--threads 1``: two intra-op threads then spin
against other processes and the stage runs 10-20x slower.

    python benchmarks/appearance_speed.py [--objects a,b,...] [--threads N] [--out speed.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import fancy123  # noqa: F401  (first: sets the OpenMP wait policy before torch loads)
import torch

from appearance_quality import DEV_OBJECTS, copy_state, load_case
from fancy123.components import StageContext
from fancy123.enhancers.appearance import appearance_enhancer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default=",".join(DEV_OBJECTS[:5]))
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--cache", default="/tmp/fancy123_appearance_cache")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    ctx = StageContext(progress=False)
    rows = []
    for i, name in enumerate(args.objects.split(",")):
        st = load_case(name, Path(args.cache), {"distort": 0.0, "seed": 0})["state"]
        if i == 0:
            appearance_enhancer(copy_state(st), {"iterations": 2}, ctx)  # warm-up
        if args.threads:  # the renderer's numba kernels reset torch's thread count on first use
            torch.set_num_threads(args.threads)
        t, c = time.perf_counter(), time.process_time()
        appearance_enhancer(copy_state(st), None, ctx)
        rows.append({"object": name, "faces": st.mesh.num_faces, "seconds": time.perf_counter() - t,
                     "cpu_seconds": time.process_time() - c})
        print(rows[-1], flush=True)
    out = {"threads": torch.get_num_threads(), "median_seconds": statistics.median(r["seconds"] for r in rows),
           "median_cpu_seconds": statistics.median(r["cpu_seconds"] for r in rows), "rows": rows}
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
