"""Analyses across finished ``fancy123-eval`` runs: ``fancy123-eval closure``.

The closures measure how much of the gap between a baseline and an oracle an enhancer closes
(SPEC section 5). Three stages, each ``RUN[:STAGE]`` (a run directory and a stage of its
``per_object.csv``):

- (a) ``--oracle``: unwarped views, direct unprojection (default stage ``unproject``);
- (b) ``--ghosting``: the backbone's misaligned views, direct unprojection (``unproject``);
- (c) ``--ours``: the enhancer under test (``appearance``).

Consistency closure = ``(D_b - D_c) / (D_b - D_a)`` on the mean ``mv_disagreement`` D; PSNR
closure = ``(P_c - P_b) / (P_a - P_b)`` on the mean 24-view PSNR P. 1 means the enhancer
reaches the oracle, 0 that it does no better than ghosting. Means are taken over the objects
that all three runs scored, with the same summary code as ``summary.json``. With them: the
per-object closures, their median, the number of objects where (c) is worse than (b), and per
metric (PSNR, SSIM, LPIPS) how many objects (c) is no worse than ghosting and than the initial
mesh (stage ``backbone`` of the ``--ours`` run) on.

    fancy123-eval closure --oracle outputs/eval/oracle_warp0_res256 \\
        --ghosting outputs/eval/warp3_res256 --ours outputs/eval/warp3_res256 [--json closure.json]
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

ROLES = ("oracle", "ghosting", "ours")
DEFAULT_STAGES = {"oracle": "unproject", "ghosting": "unproject", "ours": "appearance"}
# metric -> True where higher is better: what "no worse" means in the counts of (c) below
NO_WORSE_METRICS = {"psnr": True, "ssim": True, "lpips": False}


class AnalysisError(ValueError):
    """A run directory or stage that the analysis cannot use (one line, for the CLI)."""


@dataclass(frozen=True)
class StageRef:
    """One stage of one finished evaluation run."""

    run: Path
    stage: str

    @classmethod
    def parse(cls, text: str, default_stage: str) -> "StageRef":
        """``RUN`` or ``RUN:STAGE``; a ``:`` belongs to the path when the whole text is a folder."""
        head, sep, tail = text.rpartition(":")
        if sep and tail and not Path(text).is_dir():
            return cls(Path(head), tail)
        return cls(Path(text), default_stage)

    def __str__(self) -> str:
        return f"{self.run}:{self.stage}"


def read_rows(run: Path) -> list[dict]:
    """The rows of ``run/per_object.csv``: numbers as floats, empty cells left out."""
    path = run / "per_object.csv"
    if not path.is_file():
        raise AnalysisError(f"{path}: not found (expected a finished fancy123-eval run directory)")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        row = {"object": r["object"], "stage": r["stage"]}
        for k, v in r.items():
            if k not in row and v not in ("", None):
                try:
                    row[k] = float(v)
                except ValueError as exc:
                    raise AnalysisError(f"{path}: column {k!r} of {r['object']}/{r['stage']} is not a number: {v!r}") from exc
        out.append(row)
    return out


def stage_rows(ref: StageRef, cache: dict[Path, list[dict]]) -> dict[str, dict]:
    """``{object: row}`` of one stage, in the CSV's order."""
    if ref.run not in cache:
        cache[ref.run] = read_rows(ref.run)
    rows = {r["object"]: r for r in cache[ref.run] if r["stage"] == ref.stage}
    if not rows:
        stages = sorted({r["stage"] for r in cache[ref.run]})
        raise AnalysisError(f"{ref.run}/per_object.csv has no stage {ref.stage!r} (it has {', '.join(stages)})")
    return rows


def gap_closure(baseline: float, ours: float, oracle: float) -> float:
    """``(ours - baseline) / (oracle - baseline)`` for a higher-is-better quantity; NaN when
    the oracle is no different from the baseline."""
    return (ours - baseline) / (oracle - baseline) if oracle != baseline else math.nan


def closures(a: dict, b: dict, c: dict) -> dict[str, float]:
    """Consistency and PSNR closures of (c) between (b) and (a); each argument holds the
    ``mv_disagreement`` and ``psnr`` of one stage (means, or one object's values)."""
    return {"consistency": gap_closure(-b["mv_disagreement"], -c["mv_disagreement"], -a["mv_disagreement"]),
            "psnr": gap_closure(b["psnr"], c["psnr"], a["psnr"])}


def _no_worse(ours: dict[str, dict], other: dict[str, dict], names: list[str]) -> dict[str, int]:
    """Per metric, the number of objects where ``ours`` is at least as good as ``other``."""
    return {m: sum((ours[n][m] >= other[n][m]) if higher else (ours[n][m] <= other[n][m]) for n in names)
            for m, higher in NO_WORSE_METRICS.items() if all(m in ours[n] and m in other[n] for n in names)}


def protocol_differences(runs: list[Path]) -> list[str]:
    """The ``eval.*`` settings on which the runs' ``.hydra/config.yaml`` disagree (runs without
    one are skipped): closures of runs scored under different protocols compare unlike numbers."""
    import yaml

    protocols = {}
    for run in dict.fromkeys(runs):
        path = run / ".hydra" / "config.yaml"
        if path.is_file():
            protocols[run] = (yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("eval") or {}
    keys = sorted({k for p in protocols.values() for k in p})
    return [k for k in keys if len({json.dumps(p.get(k), sort_keys=True) for p in protocols.values()}) > 1]


def closure_analysis(oracle: StageRef, ghosting: StageRef, ours: StageRef) -> dict:
    """The closure report of three stages (see the module docstring); JSON-ready."""
    from .runner import SUMMARY_KEYS, summarise

    refs = dict(zip(ROLES, (oracle, ghosting, ours)))
    if str(oracle) == str(ghosting):
        log.warning("closure: --oracle and --ghosting are the same stage (%s): the closures divide by their "
                    "difference and are NaN; give the oracle run (undistorted, unwarped views)", oracle)
    differ = protocol_differences([ref.run for ref in refs.values()])
    if differ:
        log.warning("closure: the runs were scored with different eval settings (%s); their closures compare "
                    "unlike numbers", ", ".join(f"eval.{k}" for k in differ))
    cache: dict[Path, list[dict]] = {}
    per_role = {role: stage_rows(ref, cache) for role, ref in refs.items()}
    names = [n for n in per_role["ours"] if n in per_role["oracle"] and n in per_role["ghosting"]]
    if not names:
        raise AnalysisError(f"no object was scored in all of {oracle}, {ghosting} and {ours}")
    left_out = sorted(set().union(*per_role.values()) - set(names))
    if left_out:
        log.warning("closure: %d object(s) missing from some run, left out: %s", len(left_out), ", ".join(left_out))
    for role, ref in refs.items():
        missing = [n for n in names if not {"psnr", "mv_disagreement"} <= per_role[role][n].keys()]
        if missing:
            raise AnalysisError(f"{ref}: no psnr / mv_disagreement for {', '.join(missing[:3])} "
                                "(the closures need a stage that unprojects MV images)")

    def means(rows: dict[str, dict]) -> dict:
        """Stage means of the metrics over ``names``, by the code that writes ``summary.json``
        (stage diagnostics left out)."""
        stage = rows[names[0]]["stage"]
        entry = summarise([rows[n] for n in names], len(names))["stages"][stage]
        return {k: v for k, v in entry.items() if k in SUMMARY_KEYS or k in ("seconds", "faces")}

    # the initial mesh: stage `backbone` of the run under test, where it scored every object
    initial = [r for r in cache[ours.run] if r["stage"] == "backbone"]
    backbone = {r["object"]: r for r in initial} if initial else None
    if backbone is not None and not all(n in backbone for n in names):
        backbone = None
    stages = ({"backbone": means(backbone)} if backbone else {}) | {role: means(per_role[role]) for role in ROLES}
    mean = closures(stages["oracle"], stages["ghosting"], stages["ours"])
    per_object = {n: closures(per_role["oracle"][n], per_role["ghosting"][n], per_role["ours"][n]) for n in names}
    out: dict = {"objects": len(names), "inputs": {role: str(ref) for role, ref in refs.items()},
                 "consistency_closure": mean["consistency"], "psnr_closure": mean["psnr"]}
    for key in ("consistency", "psnr"):
        vals = [p[key] for p in per_object.values() if math.isfinite(p[key])]
        out[f"{key}_closure_median_per_object"] = statistics.median(vals) if vals else math.nan
        out[f"{key}_closure_negative_objects"] = sum(v < 0 for v in vals)
    out["ours_no_worse_than"] = {"ghosting": _no_worse(per_role["ours"], per_role["ghosting"], names)}
    if backbone:
        out["ours_no_worse_than"]["backbone"] = _no_worse(per_role["ours"], backbone, names)
    out["stages"] = stages
    out["left_out"] = left_out
    out["per_object"] = per_object
    return out


def format_closure(result: dict) -> str:
    """A few lines for the terminal: the closures, the win counts and the stage means."""
    n = result["objects"]
    lines = [f"{n} objects; " + ", ".join(f"{r} = {result['inputs'][r]}" for r in ROLES)]
    for key in ("consistency", "psnr"):
        lines.append(f"{key} closure {result[f'{key}_closure']:.3f} (per object: median "
                     f"{result[f'{key}_closure_median_per_object']:.3f}, "
                     f"{result[f'{key}_closure_negative_objects']} negative)")
    for other, wins in result["ours_no_worse_than"].items():
        lines.append(f"ours no worse than {other}: " + ", ".join(f"{m} {k}/{n}" for m, k in wins.items()))
    cols = ["psnr", "ssim", "lpips", "mv_disagreement", "input_psnr", "seconds"]
    lines.append("| stage | " + " | ".join(cols) + " |")
    for role, s in result["stages"].items():
        lines.append(f"| {role} | " + " | ".join("" if c not in s else f"{s[c]:.4f}" for c in cols) + " |")
    return "\n".join(lines)


def closure_command(argv: list[str]) -> int:
    """``fancy123-eval closure ...``: print the closures, optionally write them as JSON."""
    parser = argparse.ArgumentParser(prog="fancy123-eval closure", description=__doc__.split("\n\n")[0],
                                     epilog="RUN[:STAGE]: a fancy123-eval run directory and a stage of it")
    for role in ROLES:
        parser.add_argument(f"--{role}", required=True, metavar="RUN[:STAGE]",
                            help=f"default stage: {DEFAULT_STAGES[role]}")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the full result (with per-object closures)")
    args = parser.parse_args(argv)
    refs = [StageRef.parse(getattr(args, role), DEFAULT_STAGES[role]) for role in ROLES]
    try:
        result = closure_analysis(*refs)
    except AnalysisError as exc:
        print(f"fancy123-eval closure: error: {exc}", file=sys.stderr)
        return 2
    print(format_closure(result))
    if args.json:
        from ..io.atomic import atomic_write

        args.json.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(args.json) as tmp:
            tmp.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0
