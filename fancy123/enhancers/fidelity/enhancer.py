"""The ``fidelity`` enhancer: make the mesh match the input picture.

1. the input camera: ``state.input_camera``, or a camera search (``cfg.camera``) when it is None;
2. the shape: per-face Jacobians optimised toward the input view (:mod:`.deform`);
3. the colours: the input image unprojected onto the deformed mesh (mode ``overwrite``: vertices
   the input sees at a cosine of at least ``min_cos`` take its colour, the others keep theirs).

Diagnostics (``per_object.csv`` columns): ``fidelity_loss_start``, ``fidelity_loss_best``,
``fidelity_best_iteration``, ``fidelity_displacement`` (RMS vertex displacement relative to the
bounding-box diagonal), ``fidelity_input_coverage`` (share of vertices recoloured).
"""
from __future__ import annotations

import logging

import torch

from ...components import StageContext
from ...config import validate
from ...state import State
from ...unprojection import UnprojectionPlan
from ..camera_search import find_input_camera
from ...runtime import cpu_threads
from .config import FidelityConfig
from .deform import deform_to_input

log = logging.getLogger(__name__)
GREY = 0.7  # base colour of meshes without colours, for the overwrite pass


def settings(cfg) -> FidelityConfig:
    return cfg if isinstance(cfg, FidelityConfig) else validate(cfg, FidelityConfig, "enhancers.fidelity")


def fidelity_enhancer(state: State, cfg, ctx: StageContext) -> State:
    """Pipeline hook (``cfg``: :class:`FidelityConfig`, a mapping of some settings, or None)."""
    cfg = settings(cfg)
    if state.input_camera is None:
        log.info("fidelity: the state has no input camera; searching it")
        find_input_camera(state, cfg.camera, ctx)
    camera = state.input_camera.to(state.device)
    mesh = state.mesh
    with cpu_threads(mesh.device, cfg.cpu_threads):
        result = deform_to_input(mesh, state.input_image, camera, cfg, ctx.renderer, state.views)
    if result.stopped:
        log.error("fidelity: the deformation stopped (%s); keeping the best finite mesh (iteration %d)",
                  result.stopped, result.best_iteration)
    deformed = mesh.with_(vertices=result.vertices.to(mesh.vertices.dtype))
    diag = float((mesh.vertices.max(0).values - mesh.vertices.min(0).values).norm()) or 1.0
    disp = float((deformed.vertices - mesh.vertices).norm(dim=-1).square().mean().sqrt()) / diag
    log.info("fidelity: %d faces, loss %.4g -> %.4g (best iteration %d of %d), RMS displacement %.4f of the "
             "diagonal, %.1f s", mesh.num_faces, result.losses[0] if result.losses else float("nan"),
             min(result.losses, default=float("nan")), result.best_iteration, len(result.losses), disp,
             result.seconds)
    coverage = 0.0
    if cfg.unproject_input:
        h, w = state.input_image.shape[:2]
        with torch.no_grad():
            plan = UnprojectionPlan.build(deformed, camera.with_resolution((h, w)), ctx.renderer,
                                          alpha_threshold=245 / 255, erode_px=cfg.erode_px, min_cos=cfg.min_cos,
                                          cos_power=2.0, depth_tol=cfg.depth_tol, mode="overwrite")
            base = deformed.vertex_colors if deformed.vertex_colors is not None else \
                torch.full_like(deformed.vertices, GREY)
            image = state.input_image.to(state.device)[None]
            colors = plan.colors(image, base).clamp(0, 1)
            coverage = float((plan.coverage(image) > 0).float().mean())
        deformed = deformed.with_(vertex_colors=colors)
    state.mesh = deformed
    state.artifacts.update({
        "fidelity_loss_start": result.losses[0] if result.losses else float("nan"),
        "fidelity_loss_best": min(result.losses, default=float("nan")),
        "fidelity_best_iteration": result.best_iteration,
        "fidelity_displacement": disp,
        "fidelity_input_coverage": coverage,
        "fidelity_nan_stop": 1.0 if result.stopped else 0.0,
    })
    return state
