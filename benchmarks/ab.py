"""Interleaved A/B timing of two or more checkouts, so that all of them see the same load.

    git worktree add /tmp/old <commit>
    python benchmarks/ab.py old=/tmp/old new=. --case renderer [--rounds 20 --calls 5]
    python benchmarks/ab.py old=/tmp/old new=. --case appearance [--rounds 6 --calls 1]
    python benchmarks/ab.py old=/tmp/old new=. --case renderer --quick   # smoke test, ~1 min

Cases:
- ``renderer``: ``mv6_320_fwd_bwd_ms`` of ``benchmarks/renderer.py``: a forward + backward
  RGBA render (MSE to a fixed target) at InstantMesh's 6 views of 320 px, on the bundled
  object re-meshed closed to ``--faces`` faces. Built by each checkout's own
  ``benchmarks/renderer.py`` (``remesh_to``, ``fwd_bwd_target``, ``fwd_bwd``).
- ``appearance``: the ``appearance`` enhancer at its default settings on the simulated
  backbone's output for the bundled object (default settings too), as in ``make demo``.

Each checkout gets a long-lived worker process (its own ``fancy123``, numba cache and warm
caches) that builds the case once, warms up, and then waits; the driver asks the workers for
``--calls`` calls in turn, reversing the order every round. On a shared virtual machine a
separate run per version can land in a quiet or a busy minute; alternating calls is how a
difference of a few per cent shows. Prints the CPU steal over the campaign and, per checkout:
wall time (min, 10th percentile, median, 90th percentile), CPU time (all threads), and the
median's ratio to the first checkout's. Each worker also reports which ``fancy123`` it
imported and a check value of its case (the appearance stage's ``mv_disagreement``), which
must agree between checkouts that compute the same thing.
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

# torch's and numba's OpenMP pools are separate libgomp copies whose spinning idle threads
# take the cores from each other; passive waiting (as the fancy123 CLIs set it) must be set
# before torch is imported. Set here, every worker inherits it whatever its checkout does.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

CASES = ("renderer", "appearance")
RENDERER_TARGET_MS = 60.0  # the 6-view call's target (docs/benchmarks.md)


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) CPU ticks of the machine so far (Linux ``/proc/stat``; zeros elsewhere):
    on a virtual machine, time stolen by the hypervisor slows every timing."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_pct(start: tuple[int, int], end: tuple[int, int]) -> float:
    """Per cent of the machine's CPU time stolen between two :func:`cpu_ticks` readings."""
    return 100.0 * (end[0] - start[0]) / max(1, end[1] - start[1])


# --- worker side: runs inside the checkout under test (cwd), so only APIs old checkouts have ---

def _renderer_case(faces: int):
    """The 6-view forward + backward call of the checkout's own benchmark code, and no check."""
    from renderer import fwd_bwd, fwd_bwd_target, remesh_to

    from fancy123 import paths
    from fancy123.conventions import get_convention
    from fancy123.io.mesh import load_gso_object

    # built here rather than by renderer.mv6_case, which older checkouts do not have
    mesh = remesh_to(load_gso_object(paths.EXAMPLE_OBJECT), faces)
    cams = get_convention("instantmesh").mv_cameras()
    target = fwd_bwd_target(mesh, cams)
    return (lambda: fwd_bwd(mesh, cams, target)), f"{mesh.num_faces} faces"


def _appearance_case():
    """One call of the appearance stage on a fresh copy of the simulated backbone's state."""
    from fancy123.backbones.simulated import simulated_backbone
    from fancy123.components import StageContext
    try:  # the enhancer package (AppearanceConfig or None)
        from fancy123.enhancers.appearance.enhancer import appearance_enhancer
    except ImportError:  # older checkouts: one module (DictConfig or None)
        from fancy123.enhancers.appearance import appearance_enhancer

    ctx = StageContext(progress=False)
    state = simulated_backbone(None, ctx).state
    out = {}

    def call():
        out["state"] = appearance_enhancer(copy.deepcopy(state), None, ctx)

    call()
    check = f"{state.mesh.num_faces} faces, mv_disagreement {out['state'].artifacts['mv_disagreement']:.6g}"
    return call, check


def worker(case: str, faces: int) -> None:
    """Build the case, warm up, then time ``k`` calls for every line ``k`` read from stdin and
    answer with one ``wall/cpu`` pair (ms) per call."""
    here = Path(os.getcwd())
    sys.path[:0] = [str(here), str(here / "benchmarks")]  # the checkout's own code first
    import fancy123
    try:  # the CLIs' process settings; older checkouts applied them on import
        from fancy123.runtime import tune_process
        tune_process()
    except ImportError:
        pass
    fn, check = _renderer_case(faces) if case == "renderer" else _appearance_case()
    for _ in range(3 if case == "renderer" else 0):  # the appearance case ran once already
        fn()
    print(f"ready {Path(fancy123.__file__).parent} | {check}", flush=True)
    for line in sys.stdin:
        out = []
        for _ in range(int(line)):
            c, t = time.process_time(), time.perf_counter()
            fn()
            out.append(f"{(time.perf_counter() - t) * 1e3:.3f}/{(time.process_time() - c) * 1e3:.3f}")
        print(" ".join(out), flush=True)


# --- driver side ---

def spread(values: list[float]) -> str:
    """min, p10, median, p90 of ``values`` (ms)."""
    dec = statistics.quantiles(values, n=10, method="inclusive") if len(values) > 1 else [values[0]] * 9
    return (f"min {min(values):.1f} p10 {dec[0]:.1f} median {statistics.median(values):.1f} "
            f"p90 {dec[-1]:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkouts", nargs="*", help="NAME=DIR, two or more")
    ap.add_argument("--case", choices=CASES, default="renderer")
    ap.add_argument("--rounds", type=int, help="default: 20 (renderer), 6 (appearance)")
    ap.add_argument("--calls", type=int, help="calls per checkout per round; default: 5 (renderer), 1 (appearance)")
    ap.add_argument("--faces", type=int, default=50_000, help="renderer case: faces of the re-meshed object")
    ap.add_argument("--quick", action="store_true", help="smoke test: 2 rounds of 2 calls (1 of 1 for appearance)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.case, args.faces)
        return
    if len(args.checkouts) < 2 or any("=" not in c for c in args.checkouts):
        ap.error("give two or more checkouts as NAME=DIR")
    renderer = args.case == "renderer"
    if args.quick:
        rounds, calls = (2, 2) if renderer else (1, 1)
    else:
        rounds, calls = (20, 5) if renderer else (6, 1)
    rounds, calls = args.rounds or rounds, args.calls or calls

    workers = []
    for spec in args.checkouts:  # all workers build their case at once; timing starts later
        name, directory = spec.split("=", 1)
        if not (Path(directory) / "fancy123").is_dir():
            ap.error(f"{directory} is not a fancy123 checkout (no fancy123/ in it)")
        proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker", "--case", args.case,
                                 "--faces", str(args.faces)],
                                cwd=directory, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        workers.append((name, proc, [], []))
    for name, proc, _, _ in workers:
        line = proc.stdout.readline().strip()
        if not line.startswith("ready"):
            raise SystemExit(f"the worker for {name} did not start (its error is above)")
        print(f"{name:8s} {line[len('ready '):]}")
    ticks = cpu_ticks()
    for r in range(rounds):
        for _, proc, wall, cpu in (workers if r % 2 == 0 else workers[::-1]):
            time.sleep(0.05)
            proc.stdin.write(f"{calls}\n")
            proc.stdin.flush()
            for pair in proc.stdout.readline().split():
                w, c = pair.split("/")
                wall.append(float(w))
                cpu.append(float(c))
    print(f"case {args.case}: {rounds} rounds of {calls} calls per checkout, steal {steal_pct(ticks, cpu_ticks()):.1f}%")
    first = statistics.median(workers[0][2])
    for name, proc, wall, cpu in workers:
        proc.stdin.close()
        proc.wait()
        extra = (f" | under {RENDERER_TARGET_MS:.0f} ms: {sum(w < RENDERER_TARGET_MS for w in wall) / len(wall):.0%}"
                 if renderer else "")
        print(f"{name:8s} wall ms {spread(wall)} | cpu median {statistics.median(cpu):.1f} | "
              f"median / {workers[0][0]}'s {statistics.median(wall) / first:.3f}{extra}")


if __name__ == "__main__":
    main()
