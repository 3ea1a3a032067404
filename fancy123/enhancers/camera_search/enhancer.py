"""The ``camera_search`` enhancer: finds the input camera and writes it into the state.

It sets ``state.input_camera`` (one camera at the input image's size) and the diagnostics
``input_elevation_found``, ``input_azimuth_found`` (degrees), ``input_camera_confidence``,
``input_camera_iou`` and, with MV views, ``input_camera_outline_px`` (they become
``per_object.csv`` columns); the full estimate stays in
``state.artifacts["camera_estimate"]`` for the report. The mesh is not changed.
"""
from __future__ import annotations

import logging
from collections.abc import Mapping


from ...components import StageContext
from ...config import validate
from ...conventions import get_convention
from ...state import Mesh, State
from ...runtime import cpu_threads
from .config import CameraSearchConfig
from .search import CameraEstimate, search_camera

log = logging.getLogger(__name__)


def settings(cfg) -> CameraSearchConfig:
    return cfg if isinstance(cfg, CameraSearchConfig) else validate(cfg, CameraSearchConfig, "enhancers.camera_search")


def find_input_camera(state: State, cfg: CameraSearchConfig | Mapping | None, ctx: StageContext,
                      mesh: Mesh | None = None) -> CameraEstimate:
    """Search the input camera for ``mesh`` (default ``state.mesh``), store it in ``state`` and log it."""
    cfg = settings(cfg)
    conv = get_convention(state.convention)
    mesh = mesh or state.mesh
    with cpu_threads(mesh.device, cfg.cpu_threads):
        est = search_camera(mesh, state.input_image, conv, cfg, ctx.renderer, state.views)
    log.info("camera_search: elevation %.1f, azimuth %.1f, scale %.2f, fov %s, confidence %.2f, IoU %.3f "
             "(%s, %d cameras, %.1f s)", est.elevation, est.azimuth, est.scale,
             "ortho" if est.fov_y_deg is None else f"{est.fov_y_deg:.1f}", est.confidence, est.iou, est.metric,
             est.evaluated, est.seconds)
    if est.mv_fit is not None:
        log.info("camera_search: mesh fitted to the %d MV silhouettes first (loss %.4g -> %.4g, %.1f s)",
                 len(state.views), *est.mv_fit)
    if est.outline_px is not None:
        log.info("camera_search: the input's silhouette agrees with the %d MV views' to %.1f px RMS (%s)",
                 len(state.views), est.outline_px, est.outline_term)
    for note in est.notes:
        log.warning("camera_search: %s", note)
    state.input_camera = est.cameras(conv, tuple(state.input_image.shape[:2]), state.device)
    state.artifacts["input_elevation_found"] = est.elevation
    state.artifacts["input_azimuth_found"] = est.azimuth
    state.artifacts["input_camera_confidence"] = est.confidence
    state.artifacts["input_camera_iou"] = est.iou
    if est.outline_px is not None:
        state.artifacts["input_camera_outline_px"] = est.outline_px
    state.artifacts["camera_estimate"] = est
    return est


def camera_search_enhancer(state: State, cfg, ctx: StageContext) -> State:
    """Pipeline hook: find the input camera (``cfg``: :class:`CameraSearchConfig`, a mapping, or None)."""
    find_input_camera(state, cfg, ctx)
    return state
