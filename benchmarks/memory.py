"""Peak memory (resident set size) of whole CLI runs, each in its own process.

    .venv/bin/python benchmarks/memory.py [--json benchmarks/results/memory.json]

Runs, one process each, measured with ``os.wait4`` (the child's own peak RSS):

* ``demo``: what ``make demo`` runs (``fancy123`` with the default pipeline on the bundled scan);
  budget 1 GB.
* ``input_8000``: the ``mesh`` backbone on the InstantMesh example files with an 8000 x 8000
  RGBA input picture (the example's, upscaled), enhancers unproject and appearance; budget 1.5 GB.
* ``input_8000_float_decode``: for comparison, decoding the same picture to float at full size
  and recentring it (what reading an input did before pictures were reduced as uint8).

Exit code 1 when a run exceeds its budget.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FANCY123 = Path(sys.executable).with_name("fancy123")
EXAMPLE = REPO / "examples" / "instantmesh"
MB = 1e6  # budgets are decimal: 1 GB = 1000 MB


def peak_rss(cmd: list[str], env: dict | None = None) -> dict:
    """Run ``cmd``; its exit code, wall seconds and peak RSS in MB (ru_maxrss is in kB on Linux)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    return {"peak_rss_mb": round(usage.ru_maxrss * 1024 / MB, 1), "seconds": round(time.perf_counter() - t0, 1)}


def big_picture(path: Path, side: int = 8000) -> Path:
    """The InstantMesh example's input picture upscaled to side x side RGBA (bilinear)."""
    from PIL import Image
    with Image.open(EXAMPLE / "input.png") as im:
        im.convert("RGBA").resize((side, side), Image.BILINEAR).save(path, compress_level=1)
    return path


FLOAT_DECODE = ("import sys; from fancy123.io.images import read_image, recenter\n"
                "recenter(read_image(sys.argv[1]), 0.85, 512)\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args()
    results: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                 "platform": platform.platform()}, "runs": {}}
    budgets = {"demo": 1000, "input_8000": 1500}
    with tempfile.TemporaryDirectory(prefix="fancy123-memory-") as tmp:
        tmp = Path(tmp)
        runs = results["runs"]
        runs["demo"] = peak_rss([str(FANCY123), f"hydra.run.dir={tmp / 'demo'}", "progress=false"])
        picture = big_picture(tmp / "input_8000.png")
        runs["input_8000"] = peak_rss([
            str(FANCY123), f"hydra.run.dir={tmp / 'big'}", "backbone=mesh",
            f"backbone.mesh={EXAMPLE / 'meshes' / 'lion.obj'}", f"backbone.views={EXAMPLE / 'images' / 'lion.png'}",
            f"input={picture}", "enhancers=[unproject,appearance]", "progress=false"])
        runs["input_8000_float_decode"] = peak_rss([sys.executable, "-c", FLOAT_DECODE, str(picture)])
    failed = []
    for name, limit in budgets.items():
        runs[name]["budget_mb"] = limit
        runs[name]["within_budget"] = runs[name]["peak_rss_mb"] <= limit
        if not runs[name]["within_budget"]:
            failed.append(name)
    for name, r in runs.items():
        budget = f" (budget {r['budget_mb']} MB)" if "budget_mb" in r else ""
        print(f"{name:<26} peak RSS {r['peak_rss_mb']:>7.1f} MB{budget}, {r['seconds']:.1f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
