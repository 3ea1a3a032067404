"""Hook specifications: the only contract between the core and its plugins.

A plugin is a module or object with functions marked ``@fancy123.hookimpl`` whose names match
the specs below. Built-in backbones, enhancers, renderers and metrics are registered through
these same hooks (see ``fancy123/builtins/``); third-party packages expose a plugin under the
entry-point group ``fancy123`` (see ``docs/plugins.md``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from .conventions import Convention
    from .components import StageContext
    from .registry import Register
    from .state import StageRecord, State

hookspec = pluggy.HookspecMarker("fancy123")
hookimpl = pluggy.HookimplMarker("fancy123")


@hookspec
def fancy123_register_backbones(register: "Register") -> None:
    """Register backbones: ``register(name, fn, description="", config=None)``.

    ``fn(cfg, ctx) -> RunResult`` builds the first state (and, for simulated backbones, the
    evaluation-only ground truth). ``config``: the backbone's settings dataclass
    (:mod:`fancy123.config`); its defaults become the Hydra option ``backbone=<name>`` and
    ``cfg`` is a validated instance. Without one, ``cfg`` is the ``backbone`` config node (the
    plugin ships ``backbone/<name>.yaml`` through :func:`fancy123_config_dirs`). A name already
    taken by another plugin is an error.
    """


@hookspec
def fancy123_register_enhancers(register: "Register") -> None:
    """Register enhancers: ``register(name, fn, description="", config=None)``.

    ``fn(state, cfg, ctx) -> State`` improves the state; ``cfg`` is a validated instance of
    ``config`` (the settings dataclass, composed as ``enhancers.<name>``), or without one the
    ``enhancers.<name>`` config node.
    """


@hookspec
def fancy123_register_renderers(register: "Register") -> None:
    """Register renderers: ``register(name, factory, description="", config=None)``;
    ``factory(cfg)`` (``cfg``: a validated ``config`` instance, composed as ``renderer=<name>``)
    returns an object with the ``rasterize``, ``interpolate``, ``texture`` and ``antialias``
    ops of ``fancy123.render``."""


@hookspec
def fancy123_register_metrics(register: "Register") -> None:
    """Register metrics: ``register(name, fn, description="")``; ``fn.kind`` is ``"image"``
    (``fn(pred (N,H,W,3), target (N,H,W,3)) -> float``) or ``"geometry"``
    (``fn(pred: Mesh, target: Mesh) -> float``)."""


@hookspec
def fancy123_register_conventions(register: "Callable[[Convention], None]") -> None:
    """Register backbone conventions: ``register(convention)`` with a
    :class:`fancy123.conventions.Convention` (views, cameras, grid layout, mesh frame). Its
    ``name`` is what ``backbone.convention`` and ``State.convention`` refer to; a name already
    taken by another plugin is an error."""


@hookspec
def fancy123_config_dirs() -> list[str]:
    """Folders laid out as Hydra config groups (``backbone/``, ``enhancers/``, ...) that hold
    this plugin's YAML configs (presets, or the configs of components registered without a
    config class); they are added to Hydra's search path."""


@hookspec
def fancy123_run_start(cfg: Any, ctx: "StageContext") -> None:
    """Called once before the backbone runs."""


@hookspec
def fancy123_before_stage(stage: str, index: int, state: "State | None", ctx: "StageContext") -> None:
    """Called before each stage (the backbone is stage 0, with ``state`` None)."""


@hookspec
def fancy123_after_stage(stage: str, index: int, state: "State", record: "StageRecord", ctx: "StageContext") -> None:
    """Called after each stage with the stage's output state and its record."""


@hookspec
def fancy123_run_end(state: "State", ctx: "StageContext") -> None:
    """Called once after the last stage (writes the final mesh and report)."""
