"""The ``geometry`` enhancer: refine the mesh's shape from the MV normal maps (SPEC section 4).

It needs ``state.views.normals`` (world-space unit normals, as :class:`~fancy123.state.Views`
documents them): the simulated backbone provides them, the ``mesh`` backbone reads them from
``backbone.normals``. Without them it refuses with one line. The remeshing changes the topology,
so the vertex colours and ``state.base_colors`` are carried to the new vertices (nearest
surface point); later stages see an ordinary coloured mesh.

Diagnostics (``per_object.csv`` columns): ``geometry_normal_loss_start`` / ``_end`` (the normal
term), ``geometry_alpha_loss_start`` / ``_end``, ``geometry_displacement`` (RMS distance of the
new vertices to the input surface, relative to the bounding-box diagonal), ``geometry_faces``,
``geometry_edge_min_rel`` / ``geometry_edge_max_rel`` (shortest / longest edge over the mean),
``geometry_folded_edges`` (share of edges whose faces meet at more than 150 degrees),
``geometry_nan_stop``.
"""
from __future__ import annotations

import logging

import igl
import numpy as np

from ...components import StageContext
from ...config import validate
from ...runtime import cpu_threads
from ...state import InputError, State
from .config import GeometryConfig
from .optimize import refine_geometry

log = logging.getLogger(__name__)


def settings(cfg) -> GeometryConfig:
    return cfg if isinstance(cfg, GeometryConfig) else validate(cfg, GeometryConfig, "enhancers.geometry")


def geometry_enhancer(state: State, cfg, ctx: StageContext) -> State:
    """Pipeline hook (``cfg``: :class:`GeometryConfig`, a mapping of some settings, or None).
    Raises InputError when the state has no MV normal maps."""
    cfg = settings(cfg)
    if state.views is None or len(state.views) == 0 or state.views.normals is None:
        raise InputError(f"enhancer 'geometry' needs MV normal maps, but this backbone gave none (convention "
                         f"{state.convention!r}); give backbone.normals=PATH (backbone=mesh) or drop it from "
                         "enhancers=[...]")
    mesh = state.mesh
    extra = state.colors_for_unseen() if state.base_colors is not None else None
    with cpu_threads(mesh.device, cfg.cpu_threads):
        result = refine_geometry(mesh, state.views, cfg, ctx.renderer, extra=extra, progress=ctx.progress)
    if result.stopped:
        log.error("geometry: the optimisation stopped (%s); keeping the last finite mesh", result.stopped)
    out = result.mesh
    v0 = mesh.vertices.detach().double().cpu().numpy()
    diag = float(np.linalg.norm(v0.max(0) - v0.min(0))) or 1.0
    sq, _, _ = igl.point_mesh_squared_distance(out.vertices.detach().double().cpu().numpy(), v0,
                                               mesh.faces.cpu().numpy().astype(np.int64))
    disp = float(np.sqrt(sq.mean())) / diag
    q = result.quality
    log.info("geometry: %d -> %d faces, normal loss %.4f -> %.4f, alpha loss %.4f -> %.4f, %d steps, "
             "%d remeshings, RMS displacement %.4f of the diagonal, edges %.2f-%.2f x mean, %.1f s",
             mesh.num_faces, out.num_faces, result.terms_first.get("normal", float("nan")),
             result.terms_last.get("normal", float("nan")), result.terms_first.get("alpha", float("nan")),
             result.terms_last.get("alpha", float("nan")), len(result.losses), result.remeshed, disp,
             q.get("edge_min_rel", float("nan")), q.get("edge_max_rel", float("nan")), result.seconds)
    state.mesh = out
    if result.extra is not None:
        state.base_colors = result.extra
    elif state.base_colors is not None and state.base_colors.shape[0] != out.num_vertices:
        state.base_colors = None if out.vertex_colors is None else out.vertex_colors.detach().clone()
    nan = float("nan")
    state.artifacts.update({
        "geometry_normal_loss_start": result.terms_first.get("normal", nan),
        "geometry_normal_loss_end": result.terms_last.get("normal", nan),
        "geometry_alpha_loss_start": result.terms_first.get("alpha", nan),
        "geometry_alpha_loss_end": result.terms_last.get("alpha", nan),
        "geometry_displacement": disp,
        "geometry_faces": float(out.num_faces),
        "geometry_edge_min_rel": q.get("edge_min_rel", nan),
        "geometry_edge_max_rel": q.get("edge_max_rel", nan),
        "geometry_folded_edges": q.get("folded_edges", nan),
        "geometry_nan_stop": 1.0 if result.stopped else 0.0,
    })
    return state
