"""The ``unproject`` enhancer: direct unprojection of the MV images onto the mesh.

This is the paper's "ghosting mesh" baseline: the MV views disagree by a few pixels, so
their weighted mean blurs and doubles edges. It replaces the mesh's colours with
vertex colours unprojected from ``state.views`` (:mod:`fancy123.unprojection`) and stores how
much the views disagree on the mesh in ``state.artifacts["mv_disagreement"]`` (mean
weighted RGB standard deviation over vertices seen by two or more views, see
:meth:`fancy123.unprojection.UnprojectionPlan.disagreement`).

Settings: :class:`UnprojectConfig` (``enhancers.unproject.<key>``). The module imports no torch
until the enhancer runs (the registry imports the config class at start-up).
"""
from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..config import param, validate
from ..errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from ..components import StageContext
    from ..state import State

log = logging.getLogger(__name__)


@dataclass
class UnprojectionSettings:
    """How MV images colour a mesh: shared by every enhancer that unprojects them
    (``unproject``, ``appearance``), so each setting has one default, range and doc."""

    alpha_threshold: float = param(0.9608, "foreground if alpha > this (245/255, rounded up)", ge=0, lt=1)
    erode_px: int = param(3, "erode each view's foreground mask before sampling (full-res pixels)", ge=0)
    min_cos: float = param(0.05, "views more grazing than this cosine give a vertex no colour", ge=0, lt=1)
    cos_power: float = param(2.0, "unprojection weight: cosine to the view raised to this power", ge=0)
    depth_tol: float = param(0.01, "visibility: a vertex is in front if its depth <= the depth buffer "
                                   "* (1 + this)", ge=0)
    # Deviation from the paper's P (which propagates neighbours' colours to vertices no view sees):
    # an LRM mesh already has colours there, a better guess than propagation (meshes without
    # colours still propagate). +0.3-0.5 dB 24-view PSNR on 4 GSO objects for both enhancers.
    keep_unseen: bool = param(True, "vertices no view colours keep the backbone's colour, whatever ran before "
                                    "(false: propagate neighbours' colours, as the paper)")


@dataclass
class UnprojectConfig(UnprojectionSettings):
    """Direct unprojection of the backbone's MV images onto the mesh (the paper's ghosting baseline)."""


def unproject_enhancer(state: State, cfg: UnprojectConfig | Mapping | None, ctx: StageContext) -> State:
    """Colour ``state.mesh`` by unprojecting ``state.views``; raises InputError without views.
    ``cfg``: the settings (a mapping of some of them is checked and completed with the defaults;
    None: the defaults)."""
    from ..unprojection import UnprojectionPlan

    cfg = cfg if isinstance(cfg, UnprojectConfig) else validate(cfg, UnprojectConfig, "enhancers.unproject")
    if state.views is None or len(state.views) == 0:
        raise InputError("enhancer 'unproject' needs multiview images, but this backbone gave none "
                         f"(convention {state.convention!r}); drop it from enhancers=[...]")
    mesh = state.mesh
    views = state.views
    base = state.colors_for_unseen()
    keep = cfg.keep_unseen and base is not None
    plan = UnprojectionPlan.build(mesh, views.cameras.to(mesh.device), ctx.renderer,
                                  alpha_threshold=cfg.alpha_threshold, erode_px=cfg.erode_px, min_cos=cfg.min_cos,
                                  cos_power=cfg.cos_power, depth_tol=cfg.depth_tol,
                                  mode="overwrite" if keep else "blend")
    images = views.images.to(mesh.device)
    colors = plan.colors(images, base if keep else None).detach().clamp(0, 1)
    disagreement = plan.disagreement(images)
    seen = float((plan.coverage(images) > 0).float().mean())
    log.info("unproject: %d vertices, %.1f%% seen by a view, mv_disagreement %.4f",
             mesh.num_vertices, 100 * seen, disagreement)
    state.mesh = mesh.with_(vertex_colors=colors)
    state.artifacts["mv_disagreement"] = disagreement
    state.artifacts["unproject_coverage"] = seen
    return state
