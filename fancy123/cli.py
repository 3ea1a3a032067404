"""``fancy123``: run a backbone and enhancers (a Hydra app), or ``fancy123 plugins``.

Every mistake a user can make on the command line ends as one line on stderr and exit code 2:
unknown components (checked before Hydra starts), Hydra's own composition errors (unknown keys,
override syntax), and bad values (:class:`fancy123.config.ConfigError`, raised before the
backbone runs), bad input files and run directories (checked before the backbone too), and
unusable data found later. Ctrl-C ends a run with one line and exit code 130.
``hydra.verbose=true`` or ``HYDRA_FULL_ERROR=1`` shows the traceback instead.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any, Callable

from .errors import InputError
from .registry import PluginError

USER_ERRORS = (InputError, PluginError, FileNotFoundError)


def plugins_command(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="fancy123 plugins", description="List every registered component.")
    parser.add_argument("--json", action="store_true", help="print a JSON list of objects")
    parser.add_argument("--settings", action="store_true",
                        help="also list the top-level settings and each component's: key, default, accepted "
                             "values, doc (with --json: a 'settings' list per row, the top level's as kind 'run')")
    args = parser.parse_args(argv)
    from .registry import build_registry
    try:
        comps = build_registry().all()
    except PluginError as exc:
        print(f"fancy123: error: {exc}", file=sys.stderr)
        return 2
    from .config import documented
    from .conf.run import RunConfig

    def settings_of(config) -> list[dict]:
        return [{"key": key, "default": default, "accepts": accepts, "doc": doc}
                for key, default, accepts, doc in documented(config)]

    def print_settings(config) -> None:
        for row in settings_of(config):
            print(f"    {row['key']} = {json.dumps(row['default'], default=str)}  ({row['accepts']})  {row['doc']}")

    if args.json:
        rows = [{k: v for k, v in c.as_dict().items() if k != "description"} for c in comps]
        if args.settings:  # each component's settings, and the top level's as a row of kind "run"
            for row, c in zip(rows, comps):
                row["settings"] = settings_of(c.config) if c.config is not None else []
            rows.insert(0, {"name": "fancy123", "kind": "run", "plugin": "core", "source": "builtin",
                            "settings": settings_of(RunConfig)})
        print(json.dumps(rows, indent=2, default=str))
    else:
        if args.settings:
            print("top-level settings (fancy123 KEY=VALUE):")
            print_settings(RunConfig)
        wn = max(len(c.name) for c in comps)
        wp = max(len(c.plugin) for c in comps)
        for c in comps:
            print(f"{c.name:<{wn}}  {c.kind:<8}  {c.plugin:<{wp}}  {c.source:<11}  {c.description}")
            if c.needs:
                print(f"    needs: {', '.join(sorted(c.needs))}")
            if callable(c.provides):
                doc = (c.provides.__doc__ or "depends on its settings").strip().splitlines()[0]
                print(f"    provides: {doc}")
            elif c.provides is not None:
                print(f"    provides: {', '.join(sorted(c.provides)) or 'the mesh and input image only'}")
            for name, why in (c.refuses or {}).items():
                print(f"    refuses {name}: {why}")
            if args.settings and c.config is not None:
                print_settings(c.config)
    return 0


def report_error(exc: BaseException, verbose: bool, prog: str = "fancy123") -> None:
    """One line on stderr, no traceback unless the user asked for it; then exit 2."""
    if verbose:
        raise exc
    print(f"{prog}: error: {exc}", file=sys.stderr)
    sys.exit(2)


def _hydra_verbose() -> bool:
    from hydra.core.hydra_config import HydraConfig
    try:
        return bool(HydraConfig.get().verbose)
    except Exception:
        return False


def _wants_traceback(argv: list[str]) -> bool:
    """``hydra.verbose=...`` on the command line, or ``HYDRA_FULL_ERROR=1``."""
    verbose = any(a.startswith("hydra.verbose=") and a.split("=", 1)[1].lower() not in ("false", "[]", "null")
                  for a in argv)
    return verbose or os.environ.get("HYDRA_FULL_ERROR") == "1"


def hydra_error_line(exc: BaseException) -> str:
    """One line for one of Hydra's composition errors (its own message is a screenful)."""
    cause = exc.__cause__
    full_key = getattr(cause, "full_key", None)
    parent = getattr(cause, "parent_node", None)
    if full_key and parent is not None and "not in struct" in str(cause):
        section, _, name = str(full_key).rpartition(".")
        if section == "enhancers":
            return (f"{full_key}: enhancer {name!r} is not selected; enhancers=[...] selects "
                    f"{', '.join(map(str, parent.keys())) or 'none'}")
        keys = sorted(str(k) for k in parent.keys() if section or k != "hydra")
        return f"{full_key}: unknown setting; {section or 'the config'} has {', '.join(keys)}"
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.strip().startswith("See https")]
    if getattr(exc, "override", None):  # OverrideParseException: name the override it could not read
        return f"cannot read the override {exc.override!r}: {lines[0] if lines else 'syntax error'}"
    if "Available options" in str(exc):  # a missing group option: name the available ones
        start = next(i for i, ln in enumerate(lines) if ln.startswith("Available options"))
        options = [ln for ln in lines[start + 1:] if not ln.startswith(("Config search path", "provider="))]
        hint = ""
        if "hydra/launcher" in lines[0]:  # the extras' launchers are separate packages
            hint = ' (the Ray and SLURM launchers: pip install "fancy123[ray]" or "fancy123[slurm]")'
        return f"{lines[0]}; available: {', '.join(options)}{hint}"
    return "; ".join(lines[:2]) or type(exc).__name__


def run_dir_error_line(exc: OSError) -> str:
    """One line for an OSError Hydra raised while creating the run directory or its log."""
    from pathlib import Path
    name = getattr(exc, "filename", None)
    if name and isinstance(exc, (FileExistsError, NotADirectoryError)):
        blocker = next((p for p in [Path(name), *Path(name).parents] if p.exists() and not p.is_dir()), Path(name))
        return f"hydra.run.dir: {blocker} is a file, not a directory; choose another hydra.run.dir"
    where = f" {name}" if name else ""
    return f"hydra.run.dir: cannot write the run directory{where} ({exc.strerror or exc}); choose another hydra.run.dir"


def sweep_jobs() -> tuple[list[list[str]], set[str]]:
    """The overrides of every job of this multirun as the basic sweeper expands the command
    line's (none for another sweeper: it picks its jobs as it goes), ``hydra.*`` ones left out,
    and the swept keys."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra._internal.utils import get_args_parser
    from hydra.core.hydra_config import HydraConfig
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if not str(HydraConfig.get().sweeper.get("_target_", "")).endswith("BasicSweeper"):
        return [], set()
    args, _ = get_args_parser().parse_known_args(sys.argv[1:])
    parsed = [o for o in OverridesParser.create().parse_overrides(args.overrides or [])
              if not o.key_or_group.startswith("hydra")]
    swept = {o.key_or_group for o in parsed if o.is_sweep_override()}
    return [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch], swept


def check_sweep(config_name: str, check: Callable[[Any], Any]) -> None:
    """Before a multirun's first job: ``check(cfg)`` on every job's composed config, so a bad
    value in any job stops the sweep before job 0 computes anything (the error names the job
    by its swept values)."""
    from hydra import compose

    jobs, swept = sweep_jobs()
    for num, overrides in enumerate(jobs):
        try:
            check(compose(config_name, overrides=overrides))
        except USER_ERRORS as exc:
            values = " ".join(o for o in overrides if o.lstrip("+~").split("=", 1)[0] in swept)
            raise type(exc)(f"multirun job {num} ({values}): {exc}") from None


def run_hydra_app(config_name: str, task: Callable[[Any, str], Any], prog: str,
                  check: Callable[[Any], Any] | None = None) -> None:
    """Compose ``conf/<config_name>.yaml`` with Hydra (CLI overrides, multirun) and call
    ``task(cfg, run_dir)`` per job; every user error is one line on stderr and exit code 2.
    ``check(cfg)``: raises for bad settings; a multirun runs it on every job before the first."""
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.errors import HydraException
    from hydra.types import RunMode
    from omegaconf.errors import OmegaConfBaseException

    @hydra.main(config_path="conf", config_name=config_name, version_base="1.3")
    def _run(cfg) -> None:
        try:
            hc = HydraConfig.get()
            if check is not None and hc.mode == RunMode.MULTIRUN and str(hc.job.get("num", 0)) == "0":
                check_sweep(config_name, check)
            task(cfg, hc.runtime.output_dir)
        except USER_ERRORS as exc:
            report_error(exc, _hydra_verbose(), prog)

    if _wants_traceback(sys.argv[1:]):
        _run()
        return
    # Hydra prints composition errors as several lines and exits 1 unless HYDRA_FULL_ERROR is
    # set; with it set they reach this frame, which reports them in one line.
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        _run()
    except (HydraException, OmegaConfBaseException) as exc:
        print(f"{prog}: error: {hydra_error_line(exc)}", file=sys.stderr)
        sys.exit(2)
    except OSError as exc:  # Hydra could not create the run directory or its log file there
        print(f"{prog}: error: {run_dir_error_line(exc)}", file=sys.stderr)
        sys.exit(2)
    finally:
        os.environ.pop("HYDRA_FULL_ERROR", None)


INTERRUPTED = 130  # the shell's code for a process ended by SIGINT (128 + 2)


def interrupted(exc: BaseException) -> bool:
    """Ctrl-C, also when it surfaced as another error (numba's dispatcher reports a
    KeyboardInterrupt raised inside a compiled call as a SystemError)."""
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


# Python code that C calls back into while numba compiles (llvmlite's object-cache hooks):
# a KeyboardInterrupt raised there is swallowed, so the interrupt waits until it is left.
_DEFER_IN = ("numba", "llvmlite")


def install_interrupt_handler() -> None:
    """SIGINT raises KeyboardInterrupt as usual, except inside numba's compiler, where it is
    re-sent to the main thread 50 ms later; a second Ctrl-C within a second of the first is
    ignored (the run is already removing its outputs)."""
    import signal
    import threading
    import time

    main_thread = threading.main_thread().ident
    last = [-math.inf]

    def on_sigint(signum, frame):
        if time.monotonic() - last[0] < 1.0:
            return
        f = frame
        while f is not None:
            if str(f.f_globals.get("__name__", "")).startswith(_DEFER_IN):
                threading.Timer(0.05, signal.pthread_kill, (main_thread, signal.SIGINT)).start()
                return
            f = f.f_back
        last[0] = time.monotonic()
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, on_sigint)


def guard_interrupt(main: Callable[[], Any], prog: str) -> None:
    """Run ``main``; Ctrl-C ends it with one line and exit code 130 (the run removed its
    partial outputs on the way out: :meth:`fancy123.io.rundir.RunDir.discard`)."""
    install_interrupt_handler()
    try:
        main()
    except BaseException as exc:
        if isinstance(exc, SystemExit) or not interrupted(exc) or _wants_traceback(sys.argv[1:]):
            raise
        import logging
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the outputs are gone; nothing is left to stop
        print(f"{prog}: interrupted; the run's partial outputs were removed", file=sys.stderr)
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        # os._exit, not sys.exit: CPython ends the process by SIGINT instead of with our code when
        # the interrupt passed through C code that ran Python (pybind11's exec, numba's compiler),
        # and interpreter teardown has nothing left to do for a run that removed its outputs.
        os._exit(INTERRUPTED)


def _run_task(cfg, run_dir: str) -> None:
    from .pipeline import run_pipeline
    run_pipeline(cfg, run_dir)


def _check_task(cfg) -> None:
    from .pipeline import check_input_paths, plan_run
    check_input_paths(plan_run(cfg))


GROUP_KINDS = {"backbone": "backbone", "enhancers": "enhancer", "renderer": "renderer"}


def check_component_overrides(argv: list[str]) -> str | None:
    """An error line for ``backbone=``, ``enhancers=[...]`` or ``renderer=`` overrides naming
    components nobody registered and no plugin's YAML preset (Hydra's own message is a
    screenful), else None."""
    wanted = []
    for arg in argv:
        key, sep, value = arg.lstrip("+~").partition("=")
        if sep and key in GROUP_KINDS:
            names = [n.strip() for n in value.replace("[", ",").replace("]", ",").split(",") if n.strip()]
            wanted += [(GROUP_KINDS[key], n) for n in names]
    if not wanted:
        return None
    from pathlib import Path

    from .registry import build_registry, config_dirs
    registry = build_registry()
    groups = {kind: group for group, kind in GROUP_KINDS.items()}
    for kind, name in wanted:
        preset = any((Path(d) / groups[kind] / f"{name}.yaml").exists() for d in config_dirs())
        if name not in registry.names(kind) and not preset:
            return (f"unknown {kind} {name!r}; registered: {', '.join(registry.names(kind))} "
                    f"(`fancy123 plugins` lists them; install the plugin that provides it)")
    return None


def check_run_dir_overrides(argv: list[str]) -> str | None:
    """An error line when ``hydra.run.dir=`` on the command line is refused for the input paths
    given beside it (:meth:`RunDir.check_inputs`), before Hydra writes ``.hydra/`` into it; the
    run checks the composed config again (paths from presets, multirun job folders)."""
    if "-m" in argv or "--multirun" in argv:
        return None
    values = {}
    for arg in argv:
        key, sep, value = arg.lstrip("+~").partition("=")
        if sep:
            values[key] = value.strip("'\"")
    run = values.get("hydra.run.dir")
    if not run or "${" in run:
        return None
    from .io.rundir import RunDir
    from .pipeline import INPUT_FOLDERS, PATH_SETTINGS

    def given(keys):
        return [values[k] for k in keys if values.get(k) not in (None, "", "null")]
    inputs = given([k for name in PATH_SETTINGS for k in (name, f"backbone.{name}")])
    folders = given([f"backbone.{name}" for name in INPUT_FOLDERS] + ["data.root", "data.inputs"])  # eval's too
    try:
        RunDir(run, inputs, "hydra.run.dir", folders).check_inputs()
    except InputError as exc:
        return str(exc)
    return None


def precheck(argv: list[str], prog: str) -> None:
    """Exit 2 with one line when the overrides name components nobody registered, or a
    ``hydra.run.dir`` that the input paths beside it rule out."""
    try:
        problem = check_component_overrides(argv) or check_run_dir_overrides(argv)
    except PluginError as exc:
        problem = str(exc)
    if problem:
        print(f"{prog}: error: {problem}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "plugins":
        sys.exit(plugins_command(sys.argv[2:]))
    precheck(sys.argv[1:], "fancy123")
    guard_interrupt(lambda: run_hydra_app("config", _run_task, "fancy123", _check_task), "fancy123")


if __name__ == "__main__":
    from .entrypoints import fancy123
    fancy123()
