"""A/B timing of the 6-view forward + backward (``mv6_320_fwd_bwd_ms``) for two or more
checkouts, with their calls interleaved so that all of them see the same machine load.

    git worktree add /tmp/old <commit>
    python benchmarks/renderer_ab.py old=/tmp/old new=. --rounds 30 --calls 5

Each checkout gets a long-lived worker process (its own ``fancy123``, numba cache and warm
caches) that builds the benchmark mesh once and then waits; the driver asks the workers for
``--calls`` calls in turn, reversing the order every round. On a shared virtual machine,
where a separate run per version can land in a quiet or a busy minute, this is the way to see
a difference of a few per cent. Prints, per checkout: wall time (min, 10th percentile,
median, 90th percentile), CPU time, and the share of calls under 60 ms.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as fancy123 sets it, before torch loads

TARGET_MS = 60.0


def worker(faces: int) -> None:
    """Build the mesh, warm up, then time ``k`` calls for every line ``k`` read from stdin and
    answer with one ``wall/cpu`` pair (ms) per call."""
    sys.path[:0] = [os.getcwd(), str(Path(os.getcwd()) / "benchmarks")]  # the checkout's own code
    from renderer import fwd_bwd, fwd_bwd_target, remesh_to

    from fancy123 import paths
    from fancy123.conventions import get_convention
    from fancy123.io.mesh import load_gso_object

    # built here rather than by renderer.mv6_case, which older checkouts do not have
    mesh = remesh_to(load_gso_object(paths.EXAMPLE_OBJECT), faces)
    cams = get_convention("instantmesh").mv_cameras()
    target = fwd_bwd_target(mesh, cams)
    for _ in range(3):
        fwd_bwd(mesh, cams, target)

    print("ready", flush=True)
    for line in sys.stdin:
        out = []
        for _ in range(int(line)):
            c, t = time.process_time(), time.perf_counter()
            fwd_bwd(mesh, cams, target)
            out.append(f"{(time.perf_counter() - t) * 1e3:.3f}/{(time.process_time() - c) * 1e3:.3f}")
        print(" ".join(out), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkouts", nargs="*", help="NAME=DIR, two or more")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--calls", type=int, default=5, help="calls per checkout per round")
    ap.add_argument("--faces", type=int, default=50_000)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.faces)
        return
    if len(args.checkouts) < 2 or any("=" not in c for c in args.checkouts):
        ap.error("give two or more checkouts as NAME=DIR")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import cpu_ticks, steal_pct

    workers = []
    for spec in args.checkouts:
        name, directory = spec.split("=", 1)
        if not (Path(directory) / "fancy123").is_dir():
            ap.error(f"{directory} is not a fancy123 checkout (no fancy123/ in it)")
        proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker", "--faces", str(args.faces)],
                                cwd=directory, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if proc.stdout.readline().strip() != "ready":
            raise SystemExit(f"the worker for {name} ({directory}) did not start")
        workers.append((name, proc, [], []))
    ticks = cpu_ticks()
    for r in range(args.rounds):
        for _, proc, wall, cpu in (workers if r % 2 == 0 else workers[::-1]):
            time.sleep(0.05)
            proc.stdin.write(f"{args.calls}\n")
            proc.stdin.flush()
            for pair in proc.stdout.readline().split():
                w, c = pair.split("/")
                wall.append(float(w))
                cpu.append(float(c))
    print(f"steal {steal_pct(ticks, cpu_ticks()):.1f}%, {args.rounds} rounds of {args.calls} calls")
    for name, proc, wall, cpu in workers:
        proc.stdin.close()
        proc.wait()
        dec = statistics.quantiles(wall, n=10)
        print(f"{name:8s} wall min {min(wall):.1f} p10 {dec[0]:.1f} median {statistics.median(wall):.1f} "
              f"p90 {dec[-1]:.1f} | cpu median {statistics.median(cpu):.1f} | "
              f"under {TARGET_MS:.0f} ms: {sum(w < TARGET_MS for w in wall) / len(wall):.0%}")


if __name__ == "__main__":
    main()
