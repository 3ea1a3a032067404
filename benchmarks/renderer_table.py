"""Markdown table of a series of ``renderer.py`` results, as ``docs/benchmarks.md`` shows them.

    python benchmarks/renderer_table.py benchmarks/results/s5/campaign_*_run*.json

One row per run (in the order given, or by the run number in the file name), with the CPU
steal and the core-speed probe readings (``machine.py``) the run recorded; the 6-view times
under the 60 ms target are bold. A summary line follows.
"""
from __future__ import annotations

import argparse
import json
import re
import statistics
from pathlib import Path

TARGET_MS = 60.0


def run_number(path: Path) -> int:
    m = re.search(r"run(\d+)", path.name)
    return int(m.group(1)) if m else 0


def probe_text(probe: dict) -> str:
    if not probe:
        return "-"
    return f"{probe['one_core_ms']:.1f} / {probe['all_cores_ms']:.1f}"


def table(paths: list[Path]) -> str:
    rows = ["| run | mv6 closed ms | CPU ms | mv6 subdivided ms | raster ms | embree ms | speed-up | "
            "agreement | textured ms | steal | probe before (1 / all cores) | probe after |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    mv6 = []
    speedups = []
    for path in sorted(paths, key=run_number):
        d = json.loads(path.read_text())
        m = d["machine"]
        probes = m.get("core_probe") or [{}, {}]

        def ms(x: float) -> str:
            return f"**{x:.1f}**" if x < TARGET_MS else f"{x:.1f}"

        mv6.append(d["mv6_320_fwd_bwd_ms"])
        speedups.append(d["speedup_vs_embree"])
        rows.append(f"| {run_number(path)} | {ms(d['mv6_320_fwd_bwd_ms'])} | {d['mv6_320_fwd_bwd_cpu_ms']:.0f} | "
                    f"{ms(d['mv6_subdivided_fwd_bwd_ms'])} | {d['raster_ms']:.2f} | {d['embree_ms']:.1f} | "
                    f"{d['speedup_vs_embree']:.2f}x | {d['id_agreement']:.5f} | {d['textured_24x512_ms']:.0f} | "
                    f"{m['steal_pct']:.1f}% | {probe_text(probes[0])} | {probe_text(probes[-1])} |")
    if mv6:
        rows.append("")
        rows.append(f"{len(mv6)} runs: `mv6_320_fwd_bwd_ms` {min(mv6):.1f}-{max(mv6):.1f} (median of runs "
                    f"{statistics.median(mv6):.1f}), {sum(x < TARGET_MS for x in mv6)} under {TARGET_MS:.0f} ms; "
                    f"speed-up over embree {min(speedups):.2f}-{max(speedups):.2f}x.")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", type=Path, nargs="+", help="renderer.py JSON files")
    print(table(ap.parse_args().results))


if __name__ == "__main__":
    main()
