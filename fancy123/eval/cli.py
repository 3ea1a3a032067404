"""``fancy123-eval``: evaluate backbone + enhancers over a dataset (a Hydra app, multirun-able).

Subcommands: ``fancy123-eval closure ...`` (:mod:`.analysis`), ``fancy123-eval inputs ...``
(the input pictures to run a backbone on, :mod:`.imported`)."""
from __future__ import annotations

import sys


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "closure":
        from .analysis import closure_command
        sys.exit(closure_command(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "inputs":
        from .imported import inputs_command
        sys.exit(inputs_command(sys.argv[2:]))
    from ..cli import precheck, run_hydra_app

    precheck(sys.argv[1:], "fancy123-eval")
    run_hydra_app("eval_config", _evaluate_task, "fancy123-eval", _check_task)


def _check_task(cfg) -> None:
    from ..registry import build_registry
    from .runner import _with_first_sample, check_settings
    registry = build_registry()
    check_settings(_with_first_sample(cfg, registry), registry)


def _evaluate_task(cfg, run_dir: str) -> None:
    from .runner import evaluate
    summary = evaluate(cfg, run_dir)
    skipped = summary.get("skipped") or {}
    print(f"evaluated {summary['objects']} objects -> {run_dir}/summary.json"
          + (f" (skipped {len(skipped)} without usable backbone outputs: {', '.join(skipped)})" if skipped else ""))


if __name__ == "__main__":
    sys.exit(main())
