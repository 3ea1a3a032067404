"""The Python API: compose a run's config as the CLI does and run it (notebooks, scripts).

::

    import fancy123

    result = fancy123.run(enhancers=["appearance"], out_dir=None, device="cpu",
                          **{"enhancers.appearance.grid": 10})
    result.state.mesh                      # the final mesh
    [r.name for r in result.history]       # ["backbone", "appearance"]

See :func:`run`; ``docs/api.md`` has more examples.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from .components import RunResult
from .config import ConfigError

_GROUPS = ("backbone", "enhancers", "renderer", "eval")  # config groups: their value picks options


def override_value(value: Any) -> str:
    """``value`` in Hydra's override grammar: ``null``, ``true``, ``3``, ``0.1``, ``'a path'``,
    ``[1,2]``, ``{a:1}``. Strings are always quoted, so any text (spaces, ``=``, ``,``) stays one value."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, (str, Path)):
        # Hydra's quoted strings: backslashes are literal except in runs before a quote (or the
        # closing quote), where they are doubled; a quote inside is escaped.
        text = re.sub(r"(\\*)'", lambda m: m.group(1) * 2 + "\\'", str(value))
        text = re.sub(r"(\\+)$", lambda m: m.group(1) * 2, text)
        return f"'{text}'"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{override_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, Sequence):
        return "[" + ",".join(override_value(v) for v in value) + "]"
    raise ConfigError(f"cannot pass {type(value).__name__} {value!r} as a setting (use numbers, strings, lists)")


def overrides_list(backbone: str | None = None, enhancers: Sequence[str] | None = None,
                   settings: Mapping[str, Any] | None = None) -> list[str]:
    """Hydra override strings for :func:`compose`: group choices first, then ``key=value``."""
    out = []
    if backbone is not None:
        out.append(f"backbone={backbone}")
    if enhancers is not None:
        if isinstance(enhancers, str):
            raise ConfigError(f"enhancers={enhancers!r}: must be a list of names, e.g. [{enhancers!r}]")
        out.append("enhancers=[" + ",".join(enhancers) + "]")
    for key, value in (settings or {}).items():
        if key in _GROUPS and isinstance(value, str):
            out.append(f"{key}={value}")  # a group option, e.g. renderer="torch", eval="fast"
        elif isinstance(value, Mapping):  # a section as a dict: output={"report": False}
            out += [f"{key}.{k}={override_value(v)}" for k, v in value.items()]
        else:
            out.append(f"{key}={override_value(value)}")
    return out


def compose(backbone: str | None = None, enhancers: Sequence[str] | None = None, *, config_name: str = "config",
            **settings: Any) -> DictConfig:
    """The config the CLI would compose for the same choices (Hydra's compose API).

    Raises ConfigError (one line) for an unknown key or a value Hydra cannot parse."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from hydra.initialize import get_gh_backup, restore_gh_from_backup
    from omegaconf.errors import OmegaConfBaseException

    from .cli import check_component_overrides, hydra_error_line

    overrides = overrides_list(backbone, enhancers, settings)
    problem = check_component_overrides(overrides)
    if problem:
        raise ConfigError(problem)
    # A caller may have initialised Hydra itself (a notebook, a Hydra app): set its state
    # aside for this composition and give it back afterwards.
    outer = get_gh_backup() if GlobalHydra.instance().is_initialized() else None
    if outer is not None:
        GlobalHydra.instance().clear()
    try:
        with initialize_config_module("fancy123.conf", version_base="1.3"):
            return hydra_compose(config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as exc:
        raise ConfigError(hydra_error_line(exc)) from None
    finally:
        if outer is not None:
            restore_gh_from_backup(outer)


def run(backbone: str | None = None, enhancers: Sequence[str] | None = None, out_dir: str | Path | None = None,
        **settings: Any) -> RunResult:
    """Run a backbone and enhancers from Python, with the config the CLI composes.

    Args:
        backbone: the backbone's name (``"simulated"``, ``"mesh"``, a plugin's); None: the
            config's default (``simulated``).
        enhancers: enhancer names in run order (``[]`` runs none); None: the config's default
            (``["appearance", "fidelity"]``).
        out_dir: the run directory: the final ``mesh.glb``, stage meshes, ``report.png``,
            ``turntable.gif`` and ``config.resolved.yaml`` are written there, as by the CLI (``output.*`` decides
            which). None: nothing is written.
        **settings: any other setting, as the CLI's ``key=value``. Top-level ones as keywords
            (``seed=1, device="cpu", input="in.png"``); nested ones as dotted keys through a
            dict (``**{"enhancers.appearance.grid": 10, "backbone.mv_warp_px": 0}``) or a
            section as a dict (``output={"report": False}``). ``renderer="torch"`` picks a
            renderer. Values are Python values (numbers, strings, bools, None, lists).

    Returns:
        The run's :class:`~fancy123.components.RunResult`: ``state`` (the final state, its
        ``mesh``), ``history`` (one record per stage, each with a snapshot of its mesh, its
        seconds and diagnostics), ``run_dir`` (``out_dir`` or None) and, for the simulated
        backbone, the evaluation-only ``ground_truth`` and ``eval_info``.

    Raises:
        fancy123.config.ConfigError: an unknown key, a wrong type or an out-of-range value,
            before anything runs (the one-line message the CLI prints).
        fancy123.state.InputError: bad input files, an unusable ``out_dir``, unusable data;
            PluginError: an unknown component.

    The run itself is :func:`fancy123.pipeline.run_pipeline`, the same call the CLI makes after
    Hydra composed its config. It changes no process-wide setting (threads, allocator): call
    :func:`fancy123.runtime.tune_process` first for the CLI's CPU tuning.
    """
    from .pipeline import run_pipeline

    cfg = compose(backbone, enhancers, **settings)
    return run_pipeline(cfg, out_dir, out_dir_key="out_dir")  # checks, creates and cleans it (fancy123.io.rundir)
