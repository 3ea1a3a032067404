"""``fancy123-eval``: evaluate backbone + enhancers over a dataset (a Hydra app, multirun-able)."""
from __future__ import annotations

import sys


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "closure":
        from .analysis import closure_command
        sys.exit(closure_command(sys.argv[2:]))
    from ..cli import check_component_overrides

    problem = check_component_overrides(sys.argv[1:])
    if problem:
        print(f"fancy123-eval: error: {problem}", file=sys.stderr)
        sys.exit(2)
    import hydra
    from hydra.core.hydra_config import HydraConfig

    from ..cli import USER_ERRORS, _hydra_verbose, report_error

    @hydra.main(config_path="../conf", config_name="eval_config", version_base="1.3")
    def _run(cfg) -> None:
        from .runner import evaluate
        try:
            summary = evaluate(cfg, HydraConfig.get().runtime.output_dir)
        except USER_ERRORS as exc:
            report_error(exc, _hydra_verbose())
        print(f"evaluated {summary['objects']} objects -> {HydraConfig.get().runtime.output_dir}/summary.json")

    _run()


if __name__ == "__main__":
    sys.exit(main())
