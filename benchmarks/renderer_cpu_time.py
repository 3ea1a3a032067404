"""CPU time of the renderer's 6-view forward + backward (the ``mv6_320_fwd_bwd_ms`` case of
``renderer.py``, or with ``--mesh subdivided`` the ``mv6_subdivided_fwd_bwd_ms`` one), for
comparing code versions on a shared virtual machine.

Wall time on a VM moves with the host's load (CPU steal, shared caches); the process's CPU
time (user + system, both threads) moves much less, so it is the better measure of how much
work a change saves. Both are recorded per call, with the steal seen during the run.

To compare two commits, run the script from a worktree of each, alternating:

    git worktree add /tmp/old <commit>
    for i in 1 2 3; do
        (cd /tmp/old && python benchmarks/renderer_cpu_time.py --json /tmp/old_$i.json)
        python benchmarks/renderer_cpu_time.py --json /tmp/new_$i.json
    done
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]  # this checkout's fancy123 (not an installed one)

from machine import core_probe, cpu_ticks, steal_pct  # noqa: E402
from renderer import benchmark_args, fwd_bwd, mv6_case  # noqa: E402

from fancy123.io.mesh import load_gso_object  # noqa: E402


def main() -> None:
    ap = benchmark_args(__doc__, faces=50_000, repeats=21)
    ap.add_argument("--mesh", choices=("remeshed", "subdivided"), default="remeshed",
                    help="the mesh of mv6_320_fwd_bwd_ms (default) or of mv6_subdivided_fwd_bwd_ms")
    args = ap.parse_args()

    mesh, cams, target = mv6_case(load_gso_object(args.object), args.faces, args.mesh)
    for _ in range(3):  # compile / warm caches
        fwd_bwd(mesh, cams, target)
    probes = [core_probe()]
    ticks0 = cpu_ticks()
    wall, cpu = [], []
    for _ in range(args.repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fwd_bwd(mesh, cams, target)
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    steal = steal_pct(ticks0, cpu_ticks())
    probes.append(core_probe())
    import fancy123
    result = {
        "mesh": args.mesh, "faces": int(mesh.num_faces), "views": len(cams), "res": list(cams.resolution),
        "wall_ms": {"median": statistics.median(wall), "min": min(wall)},
        "cpu_ms": {"median": statistics.median(cpu), "min": min(cpu)},
        "steal_pct": steal, "core_probe": probes,
        "fancy123": str(Path(fancy123.__file__).resolve().parent),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
