"""``fancy123-eval``: evaluate backbone + enhancers over a dataset (a Hydra app, multirun-able)."""
from __future__ import annotations

import sys


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "closure":
        from .analysis import closure_command
        sys.exit(closure_command(sys.argv[2:]))
    from ..cli import precheck, run_hydra_app

    precheck(sys.argv[1:], "fancy123-eval")
    run_hydra_app("eval_config", _evaluate_task, "fancy123-eval")


def _evaluate_task(cfg, run_dir: str) -> None:
    from .runner import evaluate
    summary = evaluate(cfg, run_dir)
    print(f"evaluated {summary['objects']} objects -> {run_dir}/summary.json")


if __name__ == "__main__":
    sys.exit(main())
