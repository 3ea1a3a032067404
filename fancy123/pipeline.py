"""Run a backbone, then the configured enhancers in order, calling the lifecycle hooks.

Every setting is checked before anything runs (:func:`plan_run`): the top level against
:class:`fancy123.conf.run.RunConfig`, each component's node against the config dataclass it
registered. A wrong type, a non-finite number, a value out of range or an unknown key stops the
run with one line (:class:`fancy123.config.ConfigError`) before the backbone starts. So do the
input paths (:func:`check_input_paths`: they exist and are readable), the background-removal
model, the device and the run directory (:class:`fancy123.io.rundir.RunDir`: writable, none of
the inputs, none of its outputs an input). The run directory is then cleaned of the previous
run's outputs; every file the run writes is listed in its manifest, and a run that does not
finish (an error, Ctrl-C) removes them. The CLI (Hydra's composition) and :func:`fancy123.run`
(the compose API) both end here.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
from omegaconf import DictConfig

from .components import RunResult, StageContext
from .conf.run import RunConfig
from .config import ConfigError, as_dict, validate
from .io.rundir import RunDir
from .registry import Component, PluginError, Registry, build_registry, get_plugin_manager
from .state import InputError, StageRecord, State

log = logging.getLogger(__name__)
COMPONENT_SECTIONS = ("backbone", "enhancers", "renderer")


@dataclass
class RunPlan:
    """A checked config: the components to run and the settings each one gets.

    Attributes:
        cfg: the composed config (what ``config.resolved.yaml`` records).
        settings: the top-level settings.
        backbone, renderer: (component, its settings).
        enhancers: (name, component, its settings) in run order.

    A component's settings are an instance of its config dataclass, or its DictConfig node
    when it registered none.
    """

    cfg: DictConfig
    settings: RunConfig
    backbone: tuple[Component, Any]
    renderer: tuple[Component, Any]
    enhancers: list[tuple[str, Component, Any]] = field(default_factory=list)


def resolve_device(name: str) -> torch.device:
    """``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:N`` as a torch device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device={name} but no CUDA device is available (use device=cpu or auto)")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise InputError(f"device={name} but only {torch.cuda.device_count()} CUDA device(s) exist")
    return dev


def enhancer_names(cfg: DictConfig) -> list[str]:
    """The selected enhancers in run order (the order of the ``enhancers=[...]`` list)."""
    enh = cfg.get("enhancers") or {}
    return list(enh.keys())


def _component_settings(comp: Component, node: Any, key: str, named: bool) -> Any:
    """``node`` validated against ``comp.config`` (the ``name`` key of named groups dropped), or
    the node itself for components registered without a config class."""
    if comp.config is None:
        return node
    values = as_dict(node, key)
    if named:
        values.pop("name", None)
    return validate(values, comp.config, key)


def _check_convention(backbone_cfg: Any) -> None:
    """``backbone.convention`` names a registered convention (checked before the backbone runs)."""
    name = backbone_cfg.get("convention") if isinstance(backbone_cfg, DictConfig) else \
        getattr(backbone_cfg, "convention", None)
    if not isinstance(name, str):
        return
    from .conventions import convention_names
    known = convention_names()
    if name not in known:
        raise ConfigError(f"backbone.convention={name}: must be one of {', '.join(sorted(known))}")


def plan_run(cfg: DictConfig, registry: Registry | None = None, extra_sections: tuple[str, ...] = ()) -> RunPlan:
    """Check every setting of ``cfg`` and look up its components (nothing runs).

    ``extra_sections``: top-level keys a caller checks itself (``fancy123-eval``: ``eval``,
    ``data``). Raises ConfigError (one line naming the key and what it accepts) or PluginError
    (an unknown component)."""
    registry = registry or build_registry()
    sections = COMPONENT_SECTIONS + tuple(extra_sections)
    top = {k: v for k, v in as_dict(cfg, "").items() if k not in sections}
    unknown = sorted(set(top) - {f.name for f in dataclasses.fields(RunConfig)})
    if unknown:
        known = sorted([f.name for f in dataclasses.fields(RunConfig)] + list(sections))
        raise ConfigError(f"{unknown[0]}: unknown setting; the config has {', '.join(known)}")
    settings = validate(top, RunConfig, "")

    bb_node = cfg.get("backbone")
    bb_name = bb_node.get("name") if isinstance(bb_node, DictConfig) else None
    if not bb_name:
        raise InputError("the backbone config has no `name` (choose one: backbone=simulated, backbone=mesh, ...)")
    bb = registry.get("backbone", bb_name)
    bb_cfg = _component_settings(bb, bb_node, "backbone", named=True)
    _check_convention(bb_cfg)

    r_node = cfg.get("renderer")
    r_name = (r_node.get("name") if isinstance(r_node, DictConfig) else None) or "torch"
    rend = registry.get("renderer", r_name)
    rend_cfg = _component_settings(rend, r_node, "renderer", named=True)

    enhancers = []
    for name in enhancer_names(cfg):
        comp = registry.get("enhancer", name)
        enhancers.append((name, comp, _component_settings(comp, cfg.enhancers[name], f"enhancers.{name}", named=False)))
    check_applicable(bb, bb_cfg, [(name, comp) for name, comp, _ in enhancers])
    return RunPlan(cfg, settings, (bb, bb_cfg), (rend, rend_cfg), enhancers)


def check_applicable(backbone: Component, backbone_cfg: Any, enhancers: list[tuple[str, Component]]) -> None:
    """Every enhancer can apply to what the backbone hands over (checked before it runs):
    InputError naming the enhancer, the backbone and what is missing, else None."""
    from .registry import STATE_PARTS
    provided = backbone.provided(backbone_cfg)
    refuses = backbone.refuses or {}
    for name, comp in enhancers:
        if name in refuses:
            raise InputError(f"enhancer {name!r} does not apply to backbone {backbone.name!r}: {refuses[name]} "
                             f"(drop it from enhancers=[...])")
        missing = sorted(comp.needs - provided) if provided is not None else []
        if missing:
            what = " and ".join(STATE_PARTS[m] for m in missing)
            # a backbone whose parts depend on its settings says when in its provides docstring
            doc = (getattr(backbone.provides, "__doc__", None) or "").strip() if callable(backbone.provides) else ""
            hint = (f"it provides {doc.splitlines()[0].rstrip('.')}" if doc
                    else "`fancy123 plugins` says what each backbone provides")
            raise InputError(f"enhancer {name!r} needs {what}, which backbone {backbone.name!r} does not provide "
                             f"with these settings ({hint}; drop {name!r} from enhancers=[...])")


# Settings that name files or folders the run reads, and what each must be.
PATH_SETTINGS = {"input": "file", "mesh": "file", "views": "file or folder", "object": "folder",
                 "input_background_model": "file"}


# Backbone settings that name the folder a backbone reads (or in run mode writes): the run
# directory may be neither it nor inside it (checked whether the folder exists yet or not).
INPUT_FOLDERS = ("outputs",)


def _path_setting(node, name: str) -> str | None:
    """The value of setting ``name`` of a checked config or a composed node when it is a set
    path, else None (also for a required value nobody set)."""
    try:
        value = node.get(name) if isinstance(node, DictConfig) else getattr(node, name, None)
    except Exception:
        value = None
    return value if isinstance(value, str) and value else None


def input_folders(plan: RunPlan) -> tuple[str, ...]:
    """Resolved paths of the backbone's set ``INPUT_FOLDERS`` settings."""
    values = (_path_setting(plan.backbone[1], name) for name in INPUT_FOLDERS)
    return tuple(str(Path(v).resolve()) for v in values if v)


def input_paths(plan: RunPlan) -> list[tuple[str, str, str]]:
    """(key, path, kind) of every set path setting: the top level's and the backbone's."""
    out = []
    for section, node in (("", plan.settings), ("backbone", plan.backbone[1])):
        for name, kind in PATH_SETTINGS.items():
            value = _path_setting(node, name)
            if value:
                out.append((f"{section}.{name}" if section else name, value, kind))
    return out


def check_input_paths(plan: RunPlan) -> None:
    """Every path setting names an existing, readable file (or folder) — checked before the
    backbone runs; InputError naming the key otherwise."""
    for key, value, kind in input_paths(plan):
        p = Path(value)
        if not p.exists():
            raise InputError(f"{key}={value}: {'folder' if kind == 'folder' else 'file'} not found")
        if kind == "file" and p.is_dir():
            raise InputError(f"{key}={value}: is a folder, not a file")
        if kind == "folder" and not p.is_dir():
            raise InputError(f"{key}={value}: is a file, not a folder")
        try:
            if p.is_dir():
                os.listdir(p)
            else:
                with open(p, "rb") as fh:
                    fh.read(1)
        except OSError as exc:
            raise InputError(f"{key}={value}: cannot read it ({exc.strerror or exc})") from None
    for node in (plan.settings, plan.backbone[1]):
        method = None if isinstance(node, DictConfig) else getattr(node, "input_background_removal", None)
        if method:
            from .io.segmentation import model_path
            model_path(method, getattr(node, "input_background_model", None))


def _input_files(plan: RunPlan) -> tuple[str, ...]:
    """Resolved paths of the files and folders the run reads (nothing may overwrite them)."""
    return tuple(dict.fromkeys(str(Path(v).resolve()) for _, v, _ in input_paths(plan)))


def make_context(plan: RunPlan, out_dir: Path | None) -> StageContext:
    rend, rend_cfg = plan.renderer
    s = plan.settings
    return StageContext(device=resolve_device(s.device), renderer=rend.obj(rend_cfg), out_dir=out_dir,
                        progress=s.progress, output=s.output, inputs=_input_files(plan))


def _pop_diagnostics(state: State) -> dict[str, float]:
    """Scalar artifacts are the stage's diagnostics: move them into its record."""
    keys = [k for k, v in state.artifacts.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return {k: float(state.artifacts.pop(k)) for k in keys}


def run_pipeline(cfg: DictConfig, out_dir: Path | str | None = None, registry: Registry | None = None,
                 on_stage: Callable[[StageRecord, State, RunResult], None] | None = None,
                 extra_sections: tuple[str, ...] = (), out_dir_key: str = "hydra.run.dir") -> RunResult:
    """Check ``cfg`` (:func:`plan_run`), then run ``cfg.backbone`` and each of ``cfg.enhancers`` in order.

    ``out_dir``: the run directory (None: write no files; see :class:`fancy123.io.rundir.RunDir`
    for what is checked and cleaned there; ``out_dir_key`` names it in messages).
    ``on_stage(record, state, result)``
    is called after every stage; it is how evaluation sees the ground truth
    (``result.ground_truth``), which enhancers never do."""
    pm = get_plugin_manager()
    registry = registry or build_registry(pm)
    plan = plan_run(cfg, registry, extra_sections)
    check_input_paths(plan)
    out_dir = Path(out_dir) if out_dir else None
    torch.manual_seed(plan.settings.seed)
    ctx = make_context(plan, out_dir)
    run_dir = RunDir(out_dir, ctx.inputs, out_dir_key, input_folders(plan)) if out_dir is not None else None
    if run_dir is not None:
        run_dir.check()
        run_dir.prepare()
    with run_dir.recording() if run_dir is not None else contextlib.nullcontext():
        try:
            return _run_stages(plan, ctx, pm, on_stage)
        except BaseException:  # an error or Ctrl-C: a run that did not finish leaves no outputs
            if run_dir is not None:
                run_dir.discard()
            raise


def _run_stages(plan: RunPlan, ctx: StageContext, pm, on_stage) -> RunResult:
    pm.hook.fancy123_run_start(cfg=plan.cfg, ctx=ctx)
    backbone, backbone_cfg = plan.backbone
    pm.hook.fancy123_before_stage(stage="backbone", index=0, state=None, ctx=ctx)
    log.info("stage 0 backbone: started")
    t0 = time.perf_counter()
    result = backbone.obj(backbone_cfg, ctx)
    if not isinstance(result, RunResult):
        raise PluginError(f"backbone {backbone.name!r} returned {type(result).__name__}, not RunResult")
    result = dataclasses.replace(result, run_dir=ctx.out_dir)
    state = result.state
    state.mesh.validate(f"mesh from backbone {backbone.name!r}")
    _finish_stage("backbone", 0, state, time.perf_counter() - t0, ctx, pm, result, on_stage)

    for index, (name, comp, comp_cfg) in enumerate(plan.enhancers, start=1):
        ctx.stage_index = index
        pm.hook.fancy123_before_stage(stage=name, index=index, state=state, ctx=ctx)
        log.info("stage %d %s: started", index, name)
        t0 = time.perf_counter()
        new_state = comp.obj(state, comp_cfg, ctx)
        if not isinstance(new_state, State):
            raise PluginError(f"enhancer {name!r} returned {type(new_state).__name__}, not State")
        new_state.mesh.validate(f"mesh from enhancer {name!r}")
        state = result.state = new_state
        _finish_stage(name, index, state, time.perf_counter() - t0, ctx, pm, result, on_stage)

    pm.hook.fancy123_run_end(state=state, ctx=ctx)
    return result


def _finish_stage(name, index, state, seconds, ctx, pm, result, on_stage) -> None:
    record = StageRecord(name=name, seconds=seconds, mesh=state.mesh.clone(), info=_pop_diagnostics(state))
    state.history.append(record)
    log.info("stage %d %s: %.2f s, %d faces", index, name, seconds, state.mesh.num_faces)
    pm.hook.fancy123_after_stage(stage=name, index=index, state=state, record=record, ctx=ctx)
    if on_stage is not None:
        on_stage(record, state, result)
