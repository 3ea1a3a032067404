"""The ``appearance`` enhancer (paper sec. 3.3): warp the MV images into agreement with the
fixed mesh, then colour the mesh by unprojecting them (``docs/appearance.md``).

Entry points: :func:`appearance_enhancer` (the pipeline hook), :func:`enhance_appearance` and
:func:`optimize_fields` (library use), all taking an :class:`AppearanceConfig`.
"""
from __future__ import annotations

import logging
import math
from typing import Any

import torch

from ...components import StageContext
from ...conventions import get_convention
from ...io.images import merge_grid, save_image
from ...state import InputError, Mesh, State, Views
from ...runtime import cpu_threads
from ...unprojection import UnprojectionPlan
from .config import AppearanceConfig
from .field import dense_field, grid_size, smoothness, warp
from .optimize import AppearanceResult, optimize_fields, settings
from .samples import plan_settings

__all__ = ["AppearanceConfig", "AppearanceResult", "appearance_enhancer", "dense_field", "enhance_appearance",
           "grid_size", "optimize_fields", "smoothness", "warp", "with_prior"]

log = logging.getLogger(__name__)


def enhance_appearance(mesh: Mesh, views: Views, cfg: AppearanceConfig | None = None, renderer: Any = None,
                       progress: bool = False, base_colors: torch.Tensor | None = None
                       ) -> tuple[Mesh, AppearanceResult, float]:
    """Optimise the fields (:func:`optimize_fields`), then unproject the full-resolution warped
    images onto ``mesh``. With ``keep_unseen``, vertices no view colours get ``base_colors``
    ((V, 3); default: the mesh's own colours).

    With ``w_prior``, ``base_colors`` are also one more observation of every vertex a view
    colours (:func:`with_prior`).

    Returns (the mesh with new vertex colours, the optimisation result, ``mv_disagreement`` of
    the warped views). ``cfg`` None means the defaults (a mapping of settings is checked too)."""
    cfg = settings(cfg)
    views = views.to(mesh.device)
    # Each iteration is many small tensor ops, where intra-op threads give little and cost sync:
    # on the 2-core dev VM, 1 thread took 5.0-7.8 s and 2 threads 6.2-7.4 s (median of 5 objects,
    # runs varying with the VM's steal time); the evaluation runs used 1 thread as well.
    with cpu_threads(mesh.device, cfg.cpu_threads):
        result = optimize_fields(mesh, views, cfg, renderer, progress=progress)
    base = mesh.vertex_colors if base_colors is None else base_colors.to(mesh.device)
    keep = cfg.keep_unseen and base is not None
    with torch.no_grad():
        plan = UnprojectionPlan.build(mesh, views.cameras, renderer,
                                      **{**plan_settings(cfg, cfg.erode_px), "mode": "overwrite" if keep else "blend"})
        colors = plan.colors(result.warped, base if keep else None)
        if base is not None and float(cfg.w_prior) > 0:
            colors = with_prior(colors, plan.view_weights(result.warped).sum(0), base.to(colors), float(cfg.w_prior))
        colors = colors.clamp(0, 1)
        disagreement = plan.disagreement(result.warped)
    return mesh.with_(vertex_colors=colors), result, disagreement


def with_prior(colors: torch.Tensor, view_weight: torch.Tensor, prior: torch.Tensor, weight: float) -> torch.Tensor:
    """The weighted mean of the views and one more observation, the backbone's colour.

    ``colors`` (V, 3) are the views' weighted mean (unprojection weights summing to
    ``view_weight`` (V,) per vertex); where some view colours a vertex the result is
    ``(view_weight * colors + weight * prior) / (view_weight + weight)``, elsewhere ``colors``
    as they are (kept or propagated by the unprojection). ``prior`` (V, 3). Returns (V, 3).

    Why: the views land on the backbone's surface wherever its shape is off, and land
    differently from each view; the backbone's colours lie on that surface already, blurred.
    With few views (2-3 per vertex) or grazing ones, one such observation at the weight of half
    a frontal view is worth as much as a view (``docs/appearance.md``)."""
    seen = view_weight > 0
    mixed = (view_weight[:, None] * colors + weight * prior) / (view_weight + weight)[:, None]
    return torch.where(seen[:, None], mixed, colors)


def _save_views(images: torch.Tensor, convention: str, path) -> None:
    """The warped views as one grid image, laid out as the backbone does (else one row)."""
    n = images.shape[0]
    rows, cols = 1, n
    try:
        layout = get_convention(convention).grid
    except InputError:  # an unknown convention only changes the layout of a diagnostic image
        layout = None
    if layout is not None and layout[0] * layout[1] == n:
        rows, cols = layout
    save_image(merge_grid(images.detach().cpu(), rows, cols), path)


def appearance_enhancer(state: State, cfg: Any, ctx: StageContext) -> State:
    """Warp the MV images into agreement, then colour the mesh by unprojecting them.

    ``cfg``: an :class:`AppearanceConfig` (None: the defaults; a composed DictConfig or dict is
    checked and converted). Raises InputError when the state has no multiview images."""
    cfg = settings(cfg)
    if state.views is None or len(state.views) == 0:
        raise InputError("enhancer 'appearance' needs multiview images, but this backbone gave none "
                         f"(convention {state.convention!r}); drop it from enhancers=[...] "
                         "(backbones without MV views get geometry and fidelity only)")
    mesh, result, disagreement = enhance_appearance(state.mesh, state.views, cfg, ctx.renderer, ctx.progress,
                                                    base_colors=state.colors_for_unseen())
    mag = float(dense_field(result.fields, tuple(state.views.images.shape[1:3])).norm(dim=-1).square().mean().sqrt())
    log.info("appearance: %d views, grid %d, best iteration %d, loss %.3g -> %.3g, field RMS %.2f px, "
             "mv_disagreement %.4f", len(state.views), result.fields.shape[1], result.best_iteration,
             result.losses[0] if result.losses else math.nan, min(result.losses, default=math.nan), mag,
             disagreement)
    state.mesh = mesh
    state.artifacts["mv_disagreement"] = disagreement
    state.artifacts["appearance_field_rms_px"] = mag
    path = ctx.stage_path("appearance", "_views.png") if cfg.save_views else None
    if path is not None:
        _save_views(result.warped, state.convention, path)
    return state
