"""The numbers of docs/results.md, "Geometry refinement", from ``fancy123-eval`` per-object CSVs.

    python docs/scripts/geometry_compare.py CSV STAGE_A CSV STAGE_B [--json OUT]

Compares stage ``STAGE_B`` of the second CSV with stage ``STAGE_A`` of the first over the objects
both hold: means of cd, fscore, normal_err, psnr, lpips, the relative change of the means, the
share of objects where B is better (lower cd / normal_err / lpips, higher fscore / psnr), and the
median of B's stage seconds.
"""
from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

LOWER = {"cd": True, "normal_err": True, "lpips": True, "fscore": False, "psnr": False}


def rows(path: Path, stage: str) -> dict[str, dict[str, float]]:
    out = {}
    for r in csv.DictReader(open(path)):
        if r["stage"] == stage:
            out[r["object"]] = {k: float(v) for k, v in r.items() if k not in ("object", "stage") and v not in ("", None)}
    return out


def compare(a: dict, b: dict) -> dict:
    names = sorted(set(a) & set(b))
    res = {"objects": len(names)}
    for m, lower in LOWER.items():
        if not all(m in a[n] and m in b[n] for n in names):
            continue
        ma = statistics.fmean(a[n][m] for n in names)
        mb = statistics.fmean(b[n][m] for n in names)
        better = sum((b[n][m] < a[n][m]) if lower else (b[n][m] > a[n][m]) for n in names)
        res[m] = {"a": ma, "b": mb, "change": (mb - ma) / ma if ma else float("nan"), "b_better_on": better}
    res["b_median_seconds"] = statistics.median(b[n]["seconds"] for n in names)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("csv_a", type=Path)
    ap.add_argument("stage_a")
    ap.add_argument("csv_b", type=Path)
    ap.add_argument("stage_b")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    res = compare(rows(args.csv_a, args.stage_a), rows(args.csv_b, args.stage_b))
    text = json.dumps(res, indent=1)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
