"""The ``unproject`` enhancer: direct unprojection of the MV images onto the mesh.

This is the paper's "ghosting mesh" baseline: the MV views disagree by a few pixels, so
their weighted mean blurs and doubles edges. It replaces the mesh's colours with
vertex colours unprojected from ``state.views`` (:mod:`fancy123.unprojection`) and stores how
much the views disagree on the mesh in ``state.artifacts["mv_disagreement"]`` (mean
weighted RGB standard deviation over vertices seen by two or more views, see
:meth:`fancy123.unprojection.UnprojectionPlan.disagreement`).

Config (``enhancers.unproject``), defaults in ``DEFAULTS``:
    alpha_threshold: 0.9608 (245/255), foreground test on the MV alpha.
    erode_px: 3, erosion of the foreground mask in pixels.
    min_cos: 0.05, views more grazing than this give no colour.
    cos_power: 2.0, weight = cos ** cos_power.
    depth_tol: 0.01, relative tolerance of the front-surface depth test.
    keep_unseen: true, vertices no view colours keep the backbone's colour (true) or get
        colours propagated from coloured neighbours (false, the paper's P).
"""
from __future__ import annotations

from ..components import StageContext, log
from ..state import InputError, State
from ..unprojection import DEFAULTS as UNPROJECT_DEFAULTS
from ..unprojection import UnprojectionPlan

DEFAULTS = {**{k: v for k, v in UNPROJECT_DEFAULTS.items() if k != "mode"}, "keep_unseen": True}


def unproject_enhancer(state: State, cfg, ctx: StageContext) -> State:
    """Colour ``state.mesh`` by unprojecting ``state.views``; raises InputError without views."""
    if state.views is None or len(state.views) == 0:
        raise InputError("enhancer 'unproject' needs multiview images, but this backbone gave none "
                         f"(convention {state.convention!r}); drop it from enhancers=[...]")
    params = {k: (cfg.get(k, v) if cfg is not None else v) for k, v in DEFAULTS.items()}
    mesh = state.mesh
    views = state.views
    # keep_unseen: vertices no view colours keep the backbone's colour instead of propagated ones.
    keep = bool(params.pop("keep_unseen")) and mesh.vertex_colors is not None
    plan = UnprojectionPlan.build(mesh, views.cameras.to(mesh.device), ctx.renderer,
                                  mode="overwrite" if keep else "blend", **params)
    images = views.images.to(mesh.device)
    colors = plan.colors(images, mesh.vertex_colors if keep else None).detach().clamp(0, 1)
    disagreement = plan.disagreement(images)
    seen = float((plan.coverage(images) > 0).float().mean())
    log.info("unproject: %d vertices, %.1f%% seen by a view, mv_disagreement %.4f",
             mesh.num_vertices, 100 * seen, disagreement)
    state.mesh = mesh.with_(vertex_colors=colors)
    state.artifacts["mv_disagreement"] = disagreement
    state.artifacts["unproject_coverage"] = seen
    return state
