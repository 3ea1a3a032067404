"""The ``input_mse`` enhancer: the paper's "input-MSE refine" baseline.

Vertex colours are optimised so that the mesh rendered from the input camera matches the input
image by MSE (RGB on white, over the input's foreground and the mesh's coverage); the shape is
not changed. It needs the input camera and runs the camera search (``camera`` section) when the
state has none. Settings: :class:`InputMSEConfig` (``enhancers.input_mse.<key>``).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

from ..config import param, section, validate
from .camera_search.config import CameraSearchConfig

log = logging.getLogger(__name__)


@dataclass
class InputMSEConfig:
    """Vertex colours fitted to the input view by MSE, no deformation (the paper's baseline)."""

    iterations: int = param(200, "Adam steps on the vertex colours", ge=0)
    lr: float = param(0.01, "Adam learning rate of the colours", gt=0)
    opt_res: int = param(512, "render and compare at this size (the input is area-downsampled)", ge=32)
    cpu_threads: int = param(1, "torch threads for the loop on CPU (0 = as is)", ge=0)
    camera: CameraSearchConfig = section(CameraSearchConfig, "camera search run when the state has no input "
                                                             "camera (enhancers.input_mse.camera.<key>)")


def input_mse_enhancer(state, cfg, ctx):
    """Pipeline hook (``cfg``: :class:`InputMSEConfig`, a mapping of some settings, or None)."""
    import math

    import torch

    from ..render import default_renderer
    from ..render.shading import UNTEXTURED_GREY
    from .camera_search import find_input_camera
    from ..runtime import cpu_threads
    from .camera_search.search import WHITE, target_images

    cfg = cfg if isinstance(cfg, InputMSEConfig) else validate(cfg, InputMSEConfig, "enhancers.input_mse")
    if state.input_camera is None:
        log.info("input_mse: the state has no input camera; searching it")
        find_input_camera(state, cfg.camera, ctx)
    mesh = state.mesh
    res = min(cfg.opt_res, int(state.input_image.shape[0]))
    cam = state.input_camera.to(state.device).with_resolution(res)
    target_rgb, _ = target_images(state.input_image.to(state.device), res)
    base = mesh.vertex_colors if mesh.vertex_colors is not None else torch.full_like(mesh.vertices, UNTEXTURED_GREY)
    colors = base.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([colors], lr=cfg.lr)
    best, best_colors, first = math.inf, base.detach().clone(), math.nan
    # the shape is fixed: rasterise once, then only shade the changing colours each step
    fixed = mesh.with_(vertices=mesh.vertices.detach())
    r = ctx.renderer or default_renderer()
    clip = cam.to_clip(fixed.vertices.to(cam.world_to_cam.dtype))
    rast = r.rasterize(clip, fixed.faces, cam.resolution)
    with cpu_threads(mesh.device, cfg.cpu_threads):
        for it in range(cfg.iterations):
            opt.zero_grad(set_to_none=True)
            img = r.shade_rgba(fixed.with_(vertex_colors=colors), rast, clip, WHITE, True)[0]
            loss = (img[..., :3] - target_rgb).square().mean()
            value = float(loss.detach())
            if it == 0:
                first = value
            if not math.isfinite(value):
                log.error("input_mse: non-finite loss at iteration %d; keeping the best colours so far", it)
                break
            if value < best:
                best, best_colors = value, colors.detach().clamp(0, 1).clone()
            loss.backward()
            opt.step()
            with torch.no_grad():
                colors.clamp_(0, 1)
    log.info("input_mse: %d vertices, MSE %.4g -> %.4g over %d steps", mesh.num_vertices, first, best, cfg.iterations)
    state.mesh = mesh.with_(vertex_colors=best_colors)
    state.artifacts["input_mse_start"] = first
    state.artifacts["input_mse_best"] = best if math.isfinite(best) else first
    return state
