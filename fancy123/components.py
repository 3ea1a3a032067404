"""The callables that plugins provide, and the context the pipeline hands them.

A **backbone** turns a config into a first :class:`~fancy123.state.State`::

    def my_backbone(cfg: DictConfig, ctx: StageContext) -> BackboneOutput

An **enhancer** improves a state and returns it (it may modify and return the same object)::

    def my_enhancer(state: State, cfg: DictConfig, ctx: StageContext) -> State

``cfg`` is the component's own config node (``backbone`` or ``enhancers.<name>``).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch

from .state import Mesh, State

log = logging.getLogger("fancy123")


@dataclass
class StageContext:
    """What a stage may use besides the state: the device, the renderer, where to put files.

    Attributes:
        device: torch device every tensor of the run lives on.
        renderer: the configured renderer backend (``fancy123.render`` ops as methods).
        out_dir: the run directory (stage files go under ``out_dir / "stages"``).
        stage_index: position of the running stage (0 = backbone); names stage files.
        progress: whether long loops should show a progress bar.
        output: what to write (``stages``, ``report``, ``report_res``; the ``output`` config).
    """

    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    renderer: Any = None
    out_dir: Path | None = None
    stage_index: int = 0
    progress: bool = True
    output: dict[str, Any] = field(default_factory=dict)

    def stage_path(self, stage: str, suffix: str) -> Path | None:
        """``out_dir/stages/NN_<stage><suffix>`` or None when the run writes no files."""
        if self.out_dir is None:
            return None
        return self.out_dir / "stages" / f"{self.stage_index:02d}_{stage}{suffix}"


@dataclass
class BackboneOutput:
    """A backbone's result. ``ground_truth`` is only set by simulated backbones; the pipeline
    keeps it away from enhancers and hands it to evaluation alone.

    Attributes:
        state: the first state.
        ground_truth: the true textured mesh in the state's frame, or None.
        eval_info: evaluation-only facts (e.g. the true input camera), never shown to enhancers.
    """

    state: State
    ground_truth: Mesh | None = None
    eval_info: dict[str, Any] = field(default_factory=dict)


class Backbone(Protocol):
    def __call__(self, cfg: Any, ctx: StageContext) -> BackboneOutput: ...


class Enhancer(Protocol):
    def __call__(self, state: State, cfg: Any, ctx: StageContext) -> State: ...

