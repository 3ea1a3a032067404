"""The callables that plugins provide, the context the pipeline hands them, and what a run returns.

A **backbone** turns its settings into the run's first result::

    def my_backbone(cfg: MyBackboneConfig, ctx: StageContext) -> RunResult

An **enhancer** improves a state and returns it (it may modify and return the same object)::

    def my_enhancer(state: State, cfg: MyEnhancerConfig, ctx: StageContext) -> State

``cfg`` is the component's settings: an instance of the config dataclass it registered
(``register(name, fn, description, config=MyEnhancerConfig)``), validated before the backbone
runs, or, for a component registered without one, its composed config node
(``backbone`` or ``enhancers.<name>``, a DictConfig).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch

from .conf.run import OutputConfig
from .render.protocol import Renderer  # noqa: F401  (the third protocol, beside Backbone and Enhancer)
from .state import Mesh, StageRecord, State


@dataclass
class StageContext:
    """What a stage may use besides the state: the device, the renderer, where to put files.

    Attributes:
        device: torch device every tensor of the run lives on.
        renderer: the configured renderer backend (``fancy123.render`` ops as methods).
        out_dir: the run directory (stage files go under ``out_dir / "stages"``), or None
            when the run writes no files.
        stage_index: position of the running stage (0 = backbone); names stage files.
        progress: whether long loops should show a progress bar.
        output: what to write (the ``output`` settings).
        inputs: resolved paths of the files the run reads; nothing may overwrite them.
    """

    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    renderer: Any = None
    out_dir: Path | None = None
    stage_index: int = 0
    progress: bool = True
    output: OutputConfig = field(default_factory=OutputConfig)
    inputs: tuple[str, ...] = ()

    def stage_path(self, stage: str, suffix: str) -> Path | None:
        """``out_dir/stages/NN_<stage><suffix>`` or None when the run writes no files."""
        if self.out_dir is None:
            return None
        return self.out_dir / "stages" / f"{self.stage_index:02d}_{stage}{suffix}"


@dataclass
class RunResult:
    """What a run gives back; a backbone returns the first one (the pipeline fills in the rest).

    Attributes:
        state: the current (after the run: the final) state, what enhancers see.
        run_dir: the run directory, or None when the run wrote no files.
        ground_truth: the true textured mesh in the state's frame; only simulated backbones
            know it. Evaluation only: the pipeline never hands it to an enhancer.
        eval_info: evaluation-only facts (e.g. ``input_camera``, the true input camera),
            never shown to enhancers.

    ``history`` (one :class:`~fancy123.state.StageRecord` per stage, the backbone first) is
    ``state.history``.
    """

    state: State
    run_dir: Path | None = None
    ground_truth: Mesh | None = None
    eval_info: dict[str, Any] = field(default_factory=dict)

    @property
    def history(self) -> list[StageRecord]:
        return self.state.history


class Backbone(Protocol):
    def __call__(self, cfg: Any, ctx: StageContext) -> RunResult: ...


class Enhancer(Protocol):
    def __call__(self, state: State, cfg: Any, ctx: StageContext) -> State: ...
