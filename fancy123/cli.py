"""``fancy123``: run a backbone and enhancers (a Hydra app), or ``fancy123 plugins``."""
from __future__ import annotations

import argparse
import json
import sys

from .registry import PluginError
from .state import InputError

USER_ERRORS = (InputError, PluginError, FileNotFoundError)


def plugins_command(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="fancy123 plugins", description="List every registered component.")
    parser.add_argument("--json", action="store_true", help="print a JSON list of objects")
    args = parser.parse_args(argv)
    from .registry import build_registry
    try:
        comps = build_registry().all()
    except PluginError as exc:
        print(f"fancy123: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps([{k: v for k, v in c.as_dict().items() if k != "description"} for c in comps], indent=2))
    else:
        wn = max(len(c.name) for c in comps)
        wp = max(len(c.plugin) for c in comps)
        for c in comps:
            print(f"{c.name:<{wn}}  {c.kind:<8}  {c.plugin:<{wp}}  {c.source:<11}  {c.description}")
    return 0


def report_error(exc: BaseException, verbose: bool) -> None:
    """One line on stderr, no traceback unless the user asked for it; then exit 2."""
    if verbose:
        raise exc
    print(f"fancy123: error: {exc}", file=sys.stderr)
    sys.exit(2)


def _hydra_verbose() -> bool:
    from hydra.core.hydra_config import HydraConfig
    try:
        return bool(HydraConfig.get().verbose)
    except Exception:
        return False


def run_app() -> None:
    import hydra
    from hydra.core.hydra_config import HydraConfig

    @hydra.main(config_path="conf", config_name="config", version_base="1.3")
    def _run(cfg) -> None:
        from .pipeline import run_pipeline
        try:
            run_pipeline(cfg, HydraConfig.get().runtime.output_dir)
        except USER_ERRORS as exc:
            report_error(exc, _hydra_verbose())

    _run()


GROUP_KINDS = {"backbone": "backbone", "enhancers": "enhancer", "renderer": "renderer"}


def check_component_overrides(argv: list[str]) -> str | None:
    """An error line for ``backbone=``, ``enhancers=[...]`` or ``renderer=`` overrides naming
    components nobody registered (Hydra's own message is a screenful), else None."""
    wanted = []
    for arg in argv:
        key, sep, value = arg.lstrip("+~").partition("=")
        if sep and key in GROUP_KINDS:
            names = [n.strip() for n in value.replace("[", ",").replace("]", ",").split(",") if n.strip()]
            wanted += [(GROUP_KINDS[key], n) for n in names]
    if not wanted:
        return None
    from .registry import build_registry
    registry = build_registry()
    for kind, name in wanted:
        if name not in registry.names(kind):
            return (f"unknown {kind} {name!r}; registered: {', '.join(registry.names(kind))} "
                    f"(`fancy123 plugins` lists them; install the plugin that provides it)")
    return None


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "plugins":
        sys.exit(plugins_command(sys.argv[2:]))
    try:
        problem = check_component_overrides(sys.argv[1:])
    except PluginError as exc:
        problem = str(exc)
    if problem:
        print(f"fancy123: error: {problem}", file=sys.stderr)
        sys.exit(2)
    run_app()


if __name__ == "__main__":
    main()
