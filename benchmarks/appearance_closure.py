"""Closures of the appearance enhancer from three `fancy123-eval` runs (SPEC section 5, issue 5).

    (a) oracle:   fancy123-eval backbone.distort=0 backbone.mv_warp_px=0 enhancers=[unproject]
    (b)+(c):      fancy123-eval backbone.distort=0 enhancers=[unproject,appearance]
                  (stage `unproject` = ghosting (b), stage `appearance` = ours (c))

    python benchmarks/appearance_closure.py --oracle RUN_A --ours RUN_BC --json out.json

Consistency closure = (D_b - D_c) / (D_b - D_a) on the mean `mv_disagreement`; PSNR closure
= (P_c - P_b) / (P_a - P_b) on the mean 24-view PSNR. Also per-object closures (median,
and how many objects are negative) and the metric means of every stage.
"""
from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path


def _rows(run: Path) -> dict[tuple[str, str], dict]:
    with open(run / "per_object.csv") as fh:
        return {(r["object"], r["stage"]): {k: (float(v) if k not in ("object", "stage") and v != "" else v)
                                            for k, v in r.items()} for r in csv.DictReader(fh)}


def closure(b: float, c: float, a: float) -> float:
    return (c - b) / (a - b) if a != b else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--oracle", type=Path, required=True)
    ap.add_argument("--ours", type=Path, required=True)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    sa = json.loads((args.oracle / "summary.json").read_text())["stages"]
    sc = json.loads((args.ours / "summary.json").read_text())["stages"]
    a, b, c, init = sa["unproject"], sc["unproject"], sc["appearance"], sc["backbone"]
    out = {
        "objects": json.loads((args.ours / "summary.json").read_text())["objects"],
        "consistency_closure": closure(-b["mv_disagreement"], -c["mv_disagreement"], -a["mv_disagreement"]),
        "psnr_closure": closure(b["psnr"], c["psnr"], a["psnr"]),
        "stages": {"backbone": init, "oracle": a, "ghosting": b, "appearance": c},
    }
    ra, rc = _rows(args.oracle), _rows(args.ours)
    names = sorted({o for o, _ in rc})
    per = {n: {"consistency": closure(-rc[(n, "unproject")]["mv_disagreement"], -rc[(n, "appearance")]["mv_disagreement"],
                                      -ra[(n, "unproject")]["mv_disagreement"]),
               "psnr": closure(rc[(n, "unproject")]["psnr"], rc[(n, "appearance")]["psnr"], ra[(n, "unproject")]["psnr"])}
           for n in names if (n, "unproject") in ra}
    for key in ("consistency", "psnr"):
        vals = [p[key] for p in per.values()]
        out[f"{key}_closure_median_per_object"] = statistics.median(vals)
        out[f"{key}_closure_negative_objects"] = sum(v < 0 for v in vals)
    out["per_object"] = per
    text = json.dumps(out, indent=2)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)
    print(json.dumps({k: v for k, v in out.items() if k not in ("per_object",)}, indent=2))


if __name__ == "__main__":
    main()
