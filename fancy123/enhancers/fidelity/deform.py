"""Jacobian-field deformation of a mesh toward the input image (the optimisation of ``fidelity``).

The variables are the per-face Jacobians ``J`` (F, 3, 3), starting at the rest ``J0``; each step
solves for the vertices (:class:`fancy123.geometry.PoissonSolver`, factorised once), renders the
coloured mesh from the input camera and takes an Adam step on
``w_rgb MSE(RGB) + w_alpha MSE(alpha) + w_laplacian mean ||L X||^2`` (X = V' - V0 or V').
The best-loss Jacobians are kept. Vertex colours are per vertex, so they move with the mesh.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from ...cameras import Cameras
from ...geometry import PoissonError, PoissonSolver, laplacian_energy, uniform_laplacian
from ...render import render_alpha, render_rgba
from ...state import Mesh, Views
from ..camera_search.search import WHITE, target_images
from .config import FidelityConfig

log = logging.getLogger(__name__)


@dataclass
class DeformResult:
    """vertices: (V, 3) float32 best deformed positions; losses: total loss per step;
    best_iteration: step of the kept vertices (-1: the rest mesh); stopped: why it stopped early."""

    vertices: torch.Tensor
    losses: list[float] = field(default_factory=list)
    best_iteration: int = -1
    stopped: str | None = None
    seconds: float = 0.0


def deform_to_input(mesh: Mesh, input_image: torch.Tensor, camera: Cameras, cfg: FidelityConfig,
                    renderer=None, views: Views | None = None) -> DeformResult:
    """Optimise per-face Jacobians so that ``mesh`` rendered by ``camera`` matches ``input_image``.

    ``views``: the backbone's MV images; with ``cfg.w_mv_alpha > 0`` their silhouettes (at
    ``cfg.mv_res``) join the loss, so that the input view cannot pull the unseen sides away.

    A non-finite loss or gradient stops the loop (``stopped`` says where); the best finite
    vertices so far are returned, never NaN ones."""
    t0 = time.perf_counter()
    rest = mesh.vertices.detach()
    res = min(cfg.opt_res, int(input_image.shape[0]))
    target_rgb, target_alpha = target_images(input_image.to(rest.device), res)
    cam = camera.with_resolution(res)
    result = DeformResult(rest.clone())
    if cfg.iterations == 0:
        return result
    lap = uniform_laplacian(mesh.faces, mesh.num_vertices, dtype=torch.float64)
    rest64 = rest.double()
    if cfg.variables == "jacobians":
        try:
            solver = PoissonSolver.build(rest, mesh.faces)
        except PoissonError as exc:
            result.stopped = str(exc)
            return result
        var = solver.rest_jacobians.float().clone().requires_grad_(True)
        positions = solver.solve
    else:  # per-vertex offsets: the comparison the Jacobian parametrisation is judged against
        var = torch.zeros_like(rest, requires_grad=True)

        def positions(offset):
            return rest64 + offset.double()
    opt = torch.optim.Adam([var], lr=cfg.lr)
    use_mv = views is not None and len(views) > 0 and cfg.w_mv_alpha > 0
    if use_mv:
        mv_res = min(cfg.mv_res, int(views.images.shape[1]))
        mv_cams = views.cameras.to(rest.device).with_resolution(mv_res)
        mv_alpha = F.interpolate(views.images[..., 3:].to(rest.device).permute(0, 3, 1, 2), size=(mv_res, mv_res),
                                 mode="area")[:, 0]
    best = math.inf
    for it in range(cfg.iterations):
        opt.zero_grad(set_to_none=True)
        verts64 = positions(var)
        verts = verts64.float()
        img = render_rgba(mesh.with_(vertices=verts), cam, background=WHITE, renderer=renderer)[0]
        loss = cfg.w_rgb * (img[..., :3] - target_rgb).square().mean() \
            + cfg.w_alpha * (img[..., 3] - target_alpha).square().mean()
        if use_mv:
            alpha = render_alpha(mesh.with_(vertices=verts), mv_cams, renderer=renderer)
            loss = loss + cfg.w_mv_alpha * (alpha - mv_alpha).square().mean()
        if cfg.w_laplacian > 0:
            x = verts64 - rest64 if cfg.laplacian_of == "offset" else verts64
            loss = loss + cfg.w_laplacian * laplacian_energy(lap, x).float()
        value = float(loss.detach())
        if not math.isfinite(value):
            result.stopped = f"non-finite loss at iteration {it}"
            break
        result.losses.append(value)
        if value < best:  # the vertices of this step's Jacobians, before the update
            best, result.best_iteration = value, it
            result.vertices = verts.detach().clone()
        loss.backward()
        if not bool(torch.isfinite(var.grad).all()):
            result.stopped = f"non-finite gradient at iteration {it}"
            break
        opt.step()
    result.seconds = time.perf_counter() - t0
    return result
