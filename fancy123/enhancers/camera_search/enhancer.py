"""The ``camera_search`` enhancer: finds the input camera and writes it into the state.

It sets ``state.input_camera`` (one camera at the input image's size) and the diagnostics
``input_elevation_found``, ``input_azimuth_found`` (degrees), ``input_camera_confidence`` and
``input_camera_iou`` (they become ``per_object.csv`` columns); the full estimate stays in
``state.artifacts["camera_estimate"]`` for the report. The mesh is not changed.
"""
from __future__ import annotations

import contextlib
import logging
from collections.abc import Mapping

import torch

from ...components import StageContext
from ...config import validate
from ...conventions import get_convention
from ...state import Mesh, State
from .config import CameraSearchConfig
from .search import CameraEstimate, search_camera

log = logging.getLogger(__name__)


@contextlib.contextmanager
def cpu_threads(device, threads: int):
    """Run the block with ``threads`` torch threads on CPU (0 or a CUDA device: unchanged)."""
    before = torch.get_num_threads()
    if torch.device(device).type == "cpu" and threads > 0:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def settings(cfg) -> CameraSearchConfig:
    return cfg if isinstance(cfg, CameraSearchConfig) else validate(cfg, CameraSearchConfig, "enhancers.camera_search")


def find_input_camera(state: State, cfg: CameraSearchConfig | Mapping | None, ctx: StageContext,
                      mesh: Mesh | None = None) -> CameraEstimate:
    """Search the input camera for ``mesh`` (default ``state.mesh``), store it in ``state`` and log it."""
    cfg = settings(cfg)
    conv = get_convention(state.convention)
    mesh = mesh or state.mesh
    with cpu_threads(mesh.device, cfg.cpu_threads):
        est = search_camera(mesh, state.input_image, conv, cfg, ctx.renderer)
    log.info("camera_search: elevation %.1f, azimuth %.1f, scale %.2f, fov %s, confidence %.2f, IoU %.3f "
             "(%s, %d cameras, %.1f s)", est.elevation, est.azimuth, est.scale,
             "ortho" if est.fov_y_deg is None else f"{est.fov_y_deg:.1f}", est.confidence, est.iou, cfg.metric,
             est.evaluated, est.seconds)
    for note in est.notes:
        log.warning("camera_search: %s", note)
    state.input_camera = est.cameras(conv, tuple(state.input_image.shape[:2]), state.device)
    state.artifacts["input_elevation_found"] = est.elevation
    state.artifacts["input_azimuth_found"] = est.azimuth
    state.artifacts["input_camera_confidence"] = est.confidence
    state.artifacts["input_camera_iou"] = est.iou
    state.artifacts["camera_estimate"] = est
    return est


def camera_search_enhancer(state: State, cfg, ctx: StageContext) -> State:
    """Pipeline hook: find the input camera (``cfg``: :class:`CameraSearchConfig`, a mapping, or None)."""
    find_input_camera(state, cfg, ctx)
    return state
