"""Run a backbone, then the configured enhancers in order, calling the lifecycle hooks."""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
from omegaconf import DictConfig, OmegaConf

from .components import BackboneOutput, StageContext
from .registry import PluginError, Registry, build_registry, get_plugin_manager
from .state import InputError, Mesh, StageRecord, State

log = logging.getLogger("fancy123")


@dataclass
class RunResult:
    """The final state, plus what only evaluation may read."""

    state: State
    ground_truth: Mesh | None = None
    eval_info: dict[str, Any] = field(default_factory=dict)

    @property
    def records(self) -> list[StageRecord]:
        return self.state.history


def resolve_device(name: str | None) -> torch.device:
    if name in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device={name} but no CUDA device is available (use device=cpu or auto)")
    return dev


def enhancer_names(cfg: DictConfig) -> list[str]:
    """The selected enhancers in run order (the order of the ``enhancers=[...]`` list)."""
    enh = cfg.get("enhancers") or {}
    return list(enh.keys())


def make_context(cfg: DictConfig, out_dir: Path | None, registry: Registry) -> StageContext:
    renderer_name = (cfg.get("renderer") or {}).get("name", "torch")
    renderer = registry.get("renderer", renderer_name).obj(cfg.get("renderer"))
    output = OmegaConf.to_container(cfg.get("output") or {}, resolve=True)
    # Files the run reads; artifact writers refuse to replace them (inputs are never modified).
    bb = cfg.get("backbone") or {}
    output["inputs"] = [str(Path(p).resolve()) for p in (cfg.get("input"), bb.get("mesh"), bb.get("views"))
                        if isinstance(p, str) and p]
    return StageContext(device=resolve_device(cfg.get("device", "auto")), renderer=renderer,
                        out_dir=Path(out_dir) if out_dir else None, progress=bool(cfg.get("progress", True)),
                        output=output)


def _pop_diagnostics(state: State) -> dict[str, float]:
    """Scalar artifacts are the stage's diagnostics: move them into its record."""
    keys = [k for k, v in state.artifacts.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return {k: float(state.artifacts.pop(k)) for k in keys}


def run_pipeline(cfg: DictConfig, out_dir: Path | str | None = None, registry: Registry | None = None,
                 on_stage: Callable[[StageRecord, State, "RunResult"], None] | None = None) -> RunResult:
    """Run ``cfg.backbone`` then each of ``cfg.enhancers`` in order.

    ``on_stage(record, state, result)`` is called after every stage; it is how evaluation sees
    the ground truth (``result.ground_truth``), which enhancers never do."""
    pm = get_plugin_manager()
    registry = registry or build_registry(pm)
    if cfg.get("seed") is not None:
        torch.manual_seed(int(cfg.seed))
    backbone_name = cfg.backbone.get("name")
    if not backbone_name:
        raise InputError("the backbone config has no `name`")
    backbone = registry.get("backbone", backbone_name)
    enhancers = [(n, registry.get("enhancer", n)) for n in enhancer_names(cfg)]
    ctx = make_context(cfg, Path(out_dir) if out_dir else None, registry)
    pm.hook.fancy123_run_start(cfg=cfg, ctx=ctx)

    pm.hook.fancy123_before_stage(stage="backbone", index=0, state=None, ctx=ctx)
    t0 = time.perf_counter()
    out: BackboneOutput = backbone.obj(cfg.backbone, ctx)
    if not isinstance(out, BackboneOutput):
        raise PluginError(f"backbone {backbone_name!r} returned {type(out).__name__}, not BackboneOutput")
    state = out.state
    state.mesh.validate(f"mesh from backbone {backbone_name!r}")
    result = RunResult(state, out.ground_truth, dict(out.eval_info))
    _finish_stage("backbone", 0, state, time.perf_counter() - t0, ctx, pm, result, on_stage)

    for index, (name, comp) in enumerate(enhancers, start=1):
        ctx.stage_index = index
        pm.hook.fancy123_before_stage(stage=name, index=index, state=state, ctx=ctx)
        t0 = time.perf_counter()
        new_state = comp.obj(state, cfg.enhancers[name], ctx)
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
