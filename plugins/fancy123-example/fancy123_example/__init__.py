"""An example Fancy123 plugin, laid out as a third-party package would be.

It adds the enhancer ``example_sharpen`` (an unsharp mask on vertex colours over the mesh
graph) with its settings declared once, as the dataclass :class:`SharpenConfig` (defaults,
docs and ranges), and a YAML preset ``enhancers/example_sharpen_strong.yaml``::

    pip install -e plugins/fancy123-example
    fancy123 enhancers=[unproject,example_sharpen] enhancers.example_sharpen.amount=0.8
    fancy123 enhancers=[unproject,example_sharpen_strong]     # the preset
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import fancy123
from fancy123.config import param

if TYPE_CHECKING:  # torch loads when the enhancer runs, not when the registry imports this module
    import torch

    from fancy123.state import State


@dataclass
class SharpenConfig:
    """Settings of ``example_sharpen`` (``enhancers.example_sharpen.<key>``)."""

    amount: float = param(0.5, "strength of the unsharp mask (0 = no change)", ge=0, le=4)
    iterations: int = param(2, "neighbour-averaging rounds of the blur it subtracts", ge=1, le=50)


def vertex_neighbour_mean(values: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Mean of each vertex's one-ring neighbours. values (V, C), faces (F, 3) int64 -> (V, C)."""
    import torch

    edges = torch.cat([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = torch.cat([edges, edges.flip(1)])
    total = torch.zeros_like(values).index_add_(0, edges[:, 0], values[edges[:, 1]])
    count = torch.zeros(values.shape[0], 1, dtype=values.dtype, device=values.device)
    count.index_add_(0, edges[:, 0], torch.ones_like(edges[:, :1], dtype=values.dtype))
    return torch.where(count > 0, total / count.clamp_min(1), values)


def sharpen(state: State, cfg: SharpenConfig, ctx) -> State:
    """Unsharp mask: colour + amount * (colour - blurred colour), ``iterations`` blur rounds.
    ``cfg``: the validated settings (checked before the backbone runs)."""
    from fancy123.state import InputError

    mesh = state.mesh
    if mesh.vertex_colors is None:
        raise InputError("example_sharpen needs vertex colours; run an enhancer that makes them first "
                         "(e.g. enhancers=[unproject,example_sharpen])")
    blurred = mesh.vertex_colors
    for _ in range(cfg.iterations):
        blurred = vertex_neighbour_mean(blurred, mesh.faces)
    sharp = (mesh.vertex_colors + cfg.amount * (mesh.vertex_colors - blurred)).clamp(0, 1)
    state.mesh = mesh.with_(vertex_colors=sharp)
    return state


@fancy123.hookimpl
def fancy123_register_enhancers(register):
    register("example_sharpen", sharpen, "unsharp mask on vertex colours (example plugin)", config=SharpenConfig)


@fancy123.hookimpl
def fancy123_config_dirs():
    # YAML presets only; the defaults come from SharpenConfig.
    return [str(Path(__file__).resolve().parent / "conf")]
