"""The optimisation of the offset grids: Adam on :func:`.losses.total`, keeping the best fields.

It runs at ``opt_res`` (the fields are in full-resolution pixels and scaled on use); the best
fields then warp the full-resolution images.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
from tqdm import tqdm

from ...config import validate
from ...state import InputError, Mesh, Views
from . import losses
from .config import AppearanceConfig
from .field import warp
from .samples import Samples


@dataclass
class AppearanceResult:
    """Outcome of :func:`optimize_fields`.

    Attributes:
        fields: (N, G, G, 2) best offset grids, pixels of the full-resolution views.
        warped: (N, H, W, 4) full-resolution images warped by ``fields``.
        losses: total loss per iteration; best_iteration: index of the kept fields.
        terms: the loss terms (floats) at the kept fields.
    """

    fields: torch.Tensor
    warped: torch.Tensor
    losses: list[float] = field(default_factory=list)
    best_iteration: int = -1
    terms: dict[str, float] = field(default_factory=dict)


def settings(cfg: Any) -> AppearanceConfig:
    """``cfg`` (an :class:`AppearanceConfig`, a mapping of its fields, or None: the defaults)
    as a checked :class:`AppearanceConfig`; raises ConfigError naming a bad key."""
    return validate(cfg, AppearanceConfig, "enhancers.appearance")


def run(samples: Samples, cfg: AppearanceConfig, num_views: int,
        progress: bool = False) -> tuple[torch.Tensor, list[float], int, dict[str, float]]:
    """``cfg.iterations`` Adam steps from zero fields. Returns the best fields (N, G, G, 2), the
    loss at every evaluation (iterations + 1 of them), the best one's index and its terms."""
    g = samples.grid
    fields = torch.zeros(num_views, g, g, 2, dtype=samples.dtype, device=samples.device, requires_grad=True)
    optim = torch.optim.Adam([fields], lr=float(cfg.lr))
    best = (math.inf, -1, fields.detach().clone(), {})
    history: list[float] = []
    iters = int(cfg.iterations)
    for it in tqdm(range(iters + 1), desc="appearance", disable=not progress, leave=False):
        terms = losses.terms(samples, fields)
        loss = losses.total(terms, cfg)
        value = float(loss.detach())
        if not math.isfinite(value):  # stop before a NaN field reaches grid_sample's backward
            raise InputError(f"enhancers.appearance: the loss is {value} at iteration {it}; lower "
                             f"enhancers.appearance.lr (now {cfg.lr:g}) or the loss weights")
        history.append(value)
        if value < best[0]:
            best = (value, it, fields.detach().clone(), {k: float(v.detach()) for k, v in terms.items()})
        if it == iters:
            break
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        if not bool(torch.isfinite(fields).all()):
            raise InputError(f"enhancers.appearance: the offset fields are not finite after iteration {it}; "
                             f"lower enhancers.appearance.lr (now {cfg.lr:g})")
    return best[2], history, best[1], best[3]


def optimize_fields(mesh: Mesh, views: Views, cfg: Any = None, renderer: Any = None,
                    progress: bool = False) -> AppearanceResult:
    """Optimise one offset grid per view so that the unprojected-then-re-rendered ``mesh`` (fixed)
    equals the warped images; returns the best fields and the full-resolution warped images.

    ``cfg``: an :class:`AppearanceConfig` (None: the defaults)."""
    cfg = settings(cfg)
    views = views.to(mesh.device)
    samples = Samples.build(mesh, views, cfg, renderer)
    fields, history, best_it, best_terms = run(samples, cfg, len(views), progress)
    with torch.no_grad():
        warped = warp(views.images.permute(0, 3, 1, 2), fields, 1.0).permute(0, 2, 3, 1).clamp(0, 1)
    return AppearanceResult(fields, warped, history, best_it, best_terms)
