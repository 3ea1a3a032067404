"""The search's proxy shape: the backbone's mesh fitted to its own MV silhouettes.

A backbone's mesh is often squeezed or bulged (``docs/simulated.md``), so that its outline
matches the input picture under no camera and the best-matching camera drifts from the true
one (``docs/fidelity.md``, "Camera search"). The MV images are evidence about the shape whose
cameras are known (the convention's), independent of the unknown input camera: a short
Jacobian-field deformation (``fancy123.geometry``, the operator ``fidelity`` uses) toward their
silhouettes undoes much of that distortion. The fitted mesh is used for the search only; the
state's mesh is not changed.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from ...geometry import PoissonError, PoissonSolver, laplacian_energy, uniform_laplacian
from ...render import render_alpha
from ...state import Mesh, Views

log = logging.getLogger(__name__)


@dataclass
class MVFit:
    """mesh: the fitted mesh (same faces and colours); loss_start / loss_best: the silhouette
    loss (mean squared coverage error over the views) before and at the kept step; seconds."""

    mesh: Mesh
    loss_start: float = math.nan
    loss_best: float = math.nan
    seconds: float = 0.0


def filled_alpha(alpha: torch.Tensor, res: int) -> torch.Tensor:
    """MV alpha (N, H, W) area-downsampled to (N, res, res) with its enclosed holes filled.

    A backbone's alpha comes from its background colour, so object regions of that colour (white
    labels, highlights) read as holes; filling what the background does not reach keeps them from
    carving the fit (a real hole, as a mug handle's, is filled too: a small error by comparison)."""
    from scipy.ndimage import binary_dilation, binary_fill_holes

    small = F.interpolate(alpha[:, None], size=(res, res), mode="area")[:, 0]
    masks = (small > 0.5).cpu().numpy()
    # the holes and their rims become opaque; the outline keeps its partial coverage (rounding it
    # up would widen every silhouette by a fraction of a pixel, and the fit inflate the mesh to match)
    holes = np.stack([binary_dilation(binary_fill_holes(m) & ~m) for m in masks])
    return torch.where(torch.from_numpy(holes).to(small.device), torch.ones_like(small), small)


def cluster_proxy(vertices: torch.Tensor, faces: torch.Tensor, target_faces: int
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A coarse stand-in of a mesh by vertex clustering on a grid whose cell gives about
    ``target_faces`` faces: each cell's vertices merge into their mean, faces that collapse are
    dropped. Returns proxy vertices (P, 3), faces (G, 3) int64 and each vertex's cell (V,) int64
    (the map that carries a proxy displacement back). ``target_faces`` >= F returns the mesh."""
    dev = vertices.device
    v = vertices.detach().double().cpu().numpy()
    f = faces.detach().cpu().numpy().astype(np.int64)
    if target_faces >= len(f):
        return vertices.detach(), faces.long(), torch.arange(len(v), device=dev)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    cell = math.sqrt(2.0 * area / max(target_faces, 1))  # ~2 triangles per cell of surface
    keys = np.floor((v - v.min(0)) / max(cell, 1e-12)).astype(np.int64)
    _, cluster = np.unique(keys, axis=0, return_inverse=True)
    cluster = cluster.reshape(-1)
    n = int(cluster.max()) + 1
    counts = np.bincount(cluster, minlength=n).astype(np.float64)
    pv = np.stack([np.bincount(cluster, weights=v[:, d], minlength=n) for d in range(3)], 1) / counts[:, None]
    pf = cluster[f]
    keep = (pf[:, 0] != pf[:, 1]) & (pf[:, 1] != pf[:, 2]) & (pf[:, 0] != pf[:, 2])
    pf = pf[keep]
    _, first = np.unique(np.sort(pf, axis=1), axis=0, return_index=True)  # one of each duplicate face
    pf = pf[np.sort(first)]
    return (torch.from_numpy(pv).to(device=dev, dtype=vertices.dtype), torch.from_numpy(pf).to(dev),
            torch.from_numpy(cluster).to(dev))


def fit_to_views(mesh: Mesh, views: Views, steps: int, lr: float, res: int, w_laplacian: float,
                 renderer=None, proxy_faces: int = 8000, calibration_steps: int = 20) -> MVFit:
    """Adam on per-face Jacobians and one global translation so that the mesh rendered at the
    views' cameras covers their alpha (compared at ``res``), with ``w_laplacian`` times the mean
    squared umbrella Laplacian of the offset keeping the deformation smooth. The lowest-loss step
    is kept; a non-finite loss stops the loop (the best finite mesh so far, at worst ``mesh``).

    The fit runs on a clustered stand-in of about ``proxy_faces`` faces (:func:`cluster_proxy`;
    rasterising costs per face, and a silhouette at ``res`` needs no more); each vertex of
    ``mesh`` then moves with its cell. Cell means lie inside the surface, so the stand-in's outline
    is a little smaller than the mesh's (1-5% of the area); ``calibration_steps`` first fit the
    stand-in to the mesh's own silhouettes, and only the offset from there is carried back
    (otherwise the fit would inflate the mesh by the stand-in's shrinkage). The returned mesh
    keeps ``mesh``'s faces and colours."""
    t0 = time.perf_counter()
    dev = mesh.vertices.device
    out = MVFit(mesh)
    if steps <= 0 or views is None or len(views) == 0:
        return out
    rest, faces, cell = cluster_proxy(mesh.vertices, mesh.faces, proxy_faces)
    proxy = Mesh(rest.float().contiguous(), faces)
    res = min(res, int(views.images.shape[1]))
    cams = views.cameras.to(dev).with_resolution(res)
    target = filled_alpha(views.alpha.to(dev).float(), res)
    try:
        solver = PoissonSolver.build(rest, faces)
    except PoissonError as exc:
        log.warning("camera_search: no MV-silhouette fit, the stand-in's %s", exc)
        out.seconds = time.perf_counter() - t0
        return out
    lap = uniform_laplacian(faces, proxy.num_vertices, dtype=torch.float64)
    jac = solver.rest_jacobians.float().clone()
    shift = torch.zeros(3, dtype=torch.float64, device=dev)  # the solve keeps centroids
    start = rest.double()

    def adam(target: torch.Tensor, jac: torch.Tensor, shift: torch.Tensor, start: torch.Tensor, n: int):
        """n steps from (jac, shift); yields (loss, silhouette loss, vertices (P, 3) float64, jac,
        shift) at every finite step; the offset is measured from ``start``."""
        jac, shift = jac.clone().requires_grad_(True), shift.clone().requires_grad_(True)
        opt = torch.optim.Adam([jac, shift], lr=lr)
        for _ in range(n):
            opt.zero_grad(set_to_none=True)
            v64 = solver.solve(jac) + shift
            sil = (render_alpha(proxy.with_(vertices=v64.float()), cams, renderer=renderer) - target).square().mean()
            loss = sil + w_laplacian * laplacian_energy(lap, v64 - start).float() if w_laplacian > 0 else sil
            value = float(loss.detach())
            if not math.isfinite(value):
                return
            yield value, float(sil.detach()), v64.detach(), jac.detach(), shift.detach()
            loss.backward()
            opt.step()

    if calibration_steps > 0:  # the stand-in fitted to the mesh's own outline: the offsets' origin
        with torch.no_grad():
            own = render_alpha(Mesh(mesh.vertices.detach().float().contiguous(), mesh.faces), cams, renderer=renderer)
        best = math.inf
        for value, _, v64, j, sh in adam(own, jac, shift, start, calibration_steps):
            if value < best:
                best, calibrated = value, (j.clone(), sh.clone(), v64.clone())
        if math.isfinite(best):
            jac, shift, start = calibrated
    best = math.inf
    for value, sil, v64, _, _ in adam(target, jac, shift, start, steps):
        if math.isnan(out.loss_start):
            out.loss_start = sil
        if value < best:
            best, out.loss_best = value, sil
            offset = (v64 - start).to(mesh.vertices.dtype)
            out.mesh = mesh.with_(vertices=mesh.vertices.detach() + offset[cell])
    out.seconds = time.perf_counter() - t0
    return out
