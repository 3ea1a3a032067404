"""Unprojection ``P(M, {I_k}, {pi_k})``: vertex colours from images seen through cameras.

For vertex ``v`` and view ``k``:

* **visible** when ``v`` is the front surface at its pixel: its view depth is at most
  ``depth_buffer * (1 + depth_tol)`` at all four pixels of its bilinear footprint (the depth
  buffer comes from the renderer's ``render_depth``), and the vertex projects into the image;
* **foreground** when the image's alpha is above ``alpha_threshold`` at all four footprint
  pixels, after eroding that mask by ``erode_px`` pixels (a (2r+1)^2 square); this test uses
  the alpha of the images handed to :meth:`UnprojectionPlan.colors`, so it follows warps;
* **weight** ``w = cos^cos_power`` with ``cos`` = dot(vertex normal, unit direction from the
  *vertex* to the camera) (orthographic: the camera's backward view axis); ``w = 0`` when
  ``cos < min_cos`` or ``cos <= 0``; the weight is zero unless visible and foreground.

Mode ``"blend"`` (the MV pass): colour = sum_k w_k c_k / sum_k w_k, ``c_k`` the bilinearly
sampled pixel at the vertex's continuous pixel position (``grid_sample``, not truncation).
Vertices no view colours take, round by round, the mean colour of their already-coloured
mesh neighbours (sparse adjacency matmuls) until all are coloured; vertices in components
no view reaches get the mean of all coloured vertices.

Mode ``"overwrite"`` (the final input-view pass of the fidelity enhancer): vertices some view
sees get the (weighted) sampled colour, all others keep ``base_colors``; no propagation.
Use it with ``min_cos=0`` to overwrite wherever ``cos > 0``.

The geometry-only part (pixel positions, visibility, weights, adjacency) is a
:class:`UnprojectionPlan`, built once per mesh and cameras; :meth:`UnprojectionPlan.colors`
is cheap and differentiable w.r.t. the images (the appearance enhancer calls it every step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import torch
import torch.nn.functional as F
from scipy.sparse import csgraph

from .cameras import Cameras
from .state import InputError, Mesh, Views

MODES = ("blend", "overwrite")


def _edges(faces: np.ndarray, num_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Directed edge list (both directions, deduplicated, sorted by row) of a triangle mesh."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0)
    e = np.concatenate([e, e[:, ::-1]], 0)
    e = e[e[:, 0] != e[:, 1]]
    key = np.unique(e[:, 0].astype(np.int64) * num_vertices + e[:, 1])
    return key // num_vertices, key % num_vertices


@dataclass
class PropagationSchedule:
    """How colours spread from a known vertex set, ring by ring (see :func:`propagate_colors`).

    Ring 0 is the known set; a vertex at graph distance r takes the mean colour of its
    neighbours at distance r - 1. Index tensors live on the mesh's device.

    Attributes:
        known: (V,) bool mask the schedule was built for.
        seeds: (K,) ids of the known vertices (ring 0).
        rings: per ring r >= 1, (src, dst, count): for every edge from ring r-1 to ring r the
            position of its ends inside their rings, and per ring-r vertex its edge count.
        unreached: ids of vertices no known vertex reaches (they get the mean known colour).
        inverse: (V,) position of each vertex in cat(seeds, ring 1, ..., ring R, unreached).
    """

    known: torch.Tensor
    seeds: torch.Tensor
    rings: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]
    unreached: torch.Tensor
    inverse: torch.Tensor

    @classmethod
    def build(cls, graph: sp.csr_matrix, known: torch.Tensor) -> "PropagationSchedule":
        """graph: scipy CSR (V, V) adjacency; known: (V,) bool."""
        device = known.device
        k = known.detach().cpu().numpy()
        nv = k.shape[0]
        seeds = np.nonzero(k)[0]
        if seeds.size:
            dist = csgraph.dijkstra(graph, unweighted=True, indices=seeds, min_only=True)
        else:
            dist = np.full(nv, np.inf)
        reach = np.isfinite(dist)
        dist = np.where(reach, dist, -1).astype(np.int64)
        order = [seeds]
        pos = np.zeros(nv, dtype=np.int64)
        pos[seeds] = np.arange(seeds.size)
        rings = []
        coo = graph.tocoo()
        src_all, dst_all = coo.row.astype(np.int64), coo.col.astype(np.int64)
        step = (dist[dst_all] == dist[src_all] + 1) & (dist[src_all] >= 0)
        src_all, dst_all = src_all[step], dst_all[step]
        ring_of_edge = dist[dst_all]
        by_ring = np.argsort(ring_of_edge, kind="stable")
        src_all, dst_all, ring_of_edge = src_all[by_ring], dst_all[by_ring], ring_of_edge[by_ring]
        bounds = np.searchsorted(ring_of_edge, np.arange(1, int(dist.max(initial=0)) + 2))
        for r in range(1, int(dist.max(initial=0)) + 1):
            members = np.nonzero(dist == r)[0]
            pos[members] = np.arange(members.size)
            order.append(members)
            sl = slice(bounds[r - 1], bounds[r])
            src, dst = pos[src_all[sl]], pos[dst_all[sl]]
            count = np.bincount(dst, minlength=members.size)
            rings.append(tuple(torch.from_numpy(a).to(device) for a in (src, dst, count)))
        unreached = np.nonzero(~reach)[0]
        order.append(unreached)
        perm = np.concatenate(order)
        inverse = np.empty(nv, dtype=np.int64)
        inverse[perm] = np.arange(nv)
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(device)  # noqa: E731
        return cls(known.detach().clone(), t(seeds), rings, t(unreached), t(inverse))

    def apply(self, colors: torch.Tensor) -> torch.Tensor:
        """Propagated colours (V, C) from ``colors`` (V, C), of which only known rows are read.
        Differentiable w.r.t. ``colors``."""
        if self.seeds.numel() == 0:
            return torch.full_like(colors, 0.5)
        vals = colors[self.seeds]
        parts = [vals]
        for src, dst, count in self.rings:
            agg = torch.zeros(count.shape[0], colors.shape[1], dtype=colors.dtype, device=colors.device)
            vals = agg.index_add(0, dst, vals[src]) / count[:, None].to(colors.dtype)
            parts.append(vals)
        if self.unreached.numel():
            parts.append(colors[self.seeds].mean(0, keepdim=True).expand(self.unreached.numel(), -1))
        return torch.cat(parts, 0)[self.inverse]


def mesh_graph(faces: torch.Tensor, num_vertices: int) -> sp.csr_matrix:
    """Vertex adjacency as a scipy CSR matrix (V, V) (for graph searches on the CPU)."""
    rows, cols = _edges(faces.detach().cpu().numpy(), num_vertices)
    return sp.csr_matrix((np.ones(rows.shape[0], dtype=np.float32), (rows, cols)), shape=(num_vertices,) * 2)


def propagate_colors(colors: torch.Tensor, known: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Fill unknown vertex colours from known neighbours, one graph ring per round.

    A vertex at graph distance r from the known set takes the mean colour of its neighbours
    at distance r - 1 (which are coloured by then), so every vertex a known vertex reaches
    gets coloured. Vertices of components without any known vertex get the mean of the
    known colours (grey 0.5 when nothing is known). Differentiable w.r.t. ``colors``.

    colors: (V, C) float; known: (V,) bool; faces: (F, 3) int64. Returns (V, C).
    """
    return PropagationSchedule.build(mesh_graph(faces, colors.shape[0]), known).apply(colors)


@dataclass
class UnprojectionPlan:
    """Everything about unprojecting onto one mesh through N cameras that images do not change.

    Attributes (V vertices, N views, H x W images):
        grid: (N, 1, V, 2) float ``grid_sample`` coordinates of each vertex (align_corners=False).
        footprint: (N, V, 4) int64 flat pixel indices (row * W + col) of the bilinear footprint.
        weights: (N, V) float geometric weights (visibility x cos^p), before the alpha test.
        graph: scipy CSR (V, V) vertex adjacency for colour propagation (None in "overwrite").
        resolution: (H, W); params: the build parameters.
    """

    grid: torch.Tensor
    footprint: torch.Tensor
    weights: torch.Tensor
    graph: sp.csr_matrix | None
    resolution: tuple[int, int]
    alpha_threshold: float
    erode_px: int
    mode: str
    _schedule: PropagationSchedule | None = None  # reused while the coloured set stays the same

    @classmethod
    def build(cls, mesh: Mesh, cameras: Cameras, renderer: Any = None, *,
              alpha_threshold: float = 245 / 255, erode_px: int = 3, min_cos: float = 0.05,
              cos_power: float = 2.0, depth_tol: float = 0.01, mode: str = "blend",
              depth: torch.Tensor | None = None) -> "UnprojectionPlan":
        """Precompute pixel positions, front-surface visibility and weights.

        The parameters are those of the module docstring; ``mode`` is ``"blend"`` (weighted mean
        + propagation) or ``"overwrite"``.

        ``renderer``: the renderer backend for the depth buffers (``ctx.renderer``; None = the
        default torch renderer). ``depth``: optional precomputed (N, H, W) depth buffers (0 = empty).
        Nothing here is differentiable (geometry is fixed during unprojection).
        """
        if mode not in MODES:
            raise InputError(f"unprojection mode must be one of {MODES}, got {mode!r}")
        with torch.no_grad():
            verts = mesh.vertices.detach()
            h, w = cameras.resolution
            if depth is None:
                from .render import render_depth
                depth = render_depth(mesh.with_(vertices=verts), cameras, renderer=renderer)
            depth = depth.detach().to(verts)
            px, vdepth = cameras.project(verts)  # (N, V, 2) x=col y=row, pixel centres at +0.5
            # bilinear footprint: the 4 pixel centres around the sample point (clamped = border)
            x0 = torch.floor(px[..., 0] - 0.5).long()
            y0 = torch.floor(px[..., 1] - 0.5).long()
            cols = torch.stack([x0, x0 + 1, x0, x0 + 1], -1).clamp(0, w - 1)
            rows = torch.stack([y0, y0, y0 + 1, y0 + 1], -1).clamp(0, h - 1)
            foot = rows * w + cols  # (N, V, 4)
            n = len(cameras)
            dbuf = depth.reshape(n, -1).gather(1, foot.reshape(n, -1)).reshape(foot.shape)
            inside = (px[..., 0] >= 0) & (px[..., 0] <= w) & (px[..., 1] >= 0) & (px[..., 1] <= h) & (vdepth > 0)
            front = ((dbuf > 0) & (vdepth[..., None] <= dbuf * (1 + depth_tol))).all(-1)
            cos = (cameras.view_directions(verts) * mesh.with_(vertices=verts).vertex_normals()[None]).sum(-1)
            wgt = torch.where((cos >= min_cos) & (cos > 0), cos.clamp_min(0) ** cos_power, torch.zeros_like(cos))
            wgt = wgt * (inside & front).to(wgt)
            grid = torch.stack([2 * px[..., 0] / w - 1, 2 * px[..., 1] / h - 1], -1)[:, None]  # (N,1,V,2)
            graph = mesh_graph(mesh.faces, mesh.num_vertices) if mode == "blend" else None
        return cls(grid, foot, wgt, graph, (h, w), float(alpha_threshold), int(erode_px), mode)

    @property
    def num_views(self) -> int:
        return int(self.weights.shape[0])

    def _check(self, images: torch.Tensor) -> None:
        if images.ndim != 4 or images.shape[-1] != 4:
            raise InputError(f"unprojection needs (N, H, W, 4) RGBA images, got {tuple(images.shape)}")
        if images.shape[0] != self.num_views:
            raise InputError(f"{images.shape[0]} images but the unprojection plan has {self.num_views} cameras")
        if tuple(images.shape[1:3]) != self.resolution:
            raise InputError(f"images are {tuple(images.shape[1:3])} but the cameras render {self.resolution}")

    def foreground(self, images: torch.Tensor) -> torch.Tensor:
        """(N, V) bool: the vertex's whole bilinear footprint is foreground in the eroded alpha mask.

        images: (N, H, W, 4)."""
        with torch.no_grad():
            mask = (images[..., 3].detach() > self.alpha_threshold).to(images.dtype)[:, None]  # (N,1,H,W)
            if self.erode_px > 0:
                r, k = self.erode_px, 2 * self.erode_px + 1
                # erosion = min-pool over a square, done separably (rows, then columns)
                mask = -F.max_pool2d(-mask, (1, k), stride=1, padding=(0, r))
                mask = -F.max_pool2d(-mask, (k, 1), stride=1, padding=(r, 0))
            n = mask.shape[0]
            fg = mask.reshape(n, -1).gather(1, self.footprint.reshape(n, -1)).reshape(self.footprint.shape)
            return (fg > 0.5).all(-1)

    def view_weights(self, images: torch.Tensor) -> torch.Tensor:
        """(N, V) weights after the alpha test of ``images`` (N, H, W, 4)."""
        return self.weights * self.foreground(images).to(self.weights)

    def sample(self, images: torch.Tensor) -> torch.Tensor:
        """Bilinear colours of every vertex in every view, (N, V, 3); differentiable.

        images: (N, H, W, 4) (only RGB is sampled)."""
        rgb = images[..., :3].permute(0, 3, 1, 2)
        out = F.grid_sample(rgb, self.grid.to(rgb), mode="bilinear", padding_mode="border", align_corners=False)
        return out[:, :, 0].permute(0, 2, 1)

    def colors(self, images: torch.Tensor, base_colors: torch.Tensor | None = None) -> torch.Tensor:
        """Vertex colours (V, 3) from ``images`` (N, H, W, 4); differentiable w.r.t. the images
        (and ``base_colors``, (V, 3), which mode "overwrite" requires)."""
        self._check(images)
        w = self.view_weights(images)  # (N, V)
        c = self.sample(images)        # (N, V, 3)
        wsum = w.sum(0)
        seen = wsum > 0
        mixed = (w[..., None] * c).sum(0) / wsum.clamp_min(1e-12)[:, None]
        if self.mode == "overwrite":
            if base_colors is None:
                raise InputError("unprojection mode 'overwrite' needs base_colors (the mesh's current colours)")
            return torch.where(seen[:, None], mixed, base_colors.to(mixed))
        if bool(seen.all()):
            return mixed
        if self._schedule is None or not torch.equal(self._schedule.known, seen):
            self._schedule = PropagationSchedule.build(self.graph, seen)
        return self._schedule.apply(mixed)

    def coverage(self, images: torch.Tensor) -> torch.Tensor:
        """(V,) int: how many views colour each vertex (after the alpha test)."""
        return (self.view_weights(images) > 0).sum(0)

    def disagreement(self, images: torch.Tensor) -> float:
        """``mv_disagreement``: how much the views disagree about the vertex colours.

        Over the vertices that at least two views colour (visible, weight > 0 and foreground
        in ``images``), per vertex the weighted standard deviation of the views' colours,
        ``sqrt(sum_k w_k ||c_k - m||^2 / sum_k w_k)`` with ``m = sum_k w_k c_k / sum_k w_k`` and
        ``||.||`` the Euclidean norm over RGB in [0, 1]; then the plain mean over those
        vertices. NaN when no vertex is seen twice.
        """
        self._check(images)
        with torch.no_grad():
            w = self.view_weights(images)
            c = self.sample(images.detach())
            multi = (w > 0).sum(0) >= 2
            if not bool(multi.any()):
                return math.nan
            w, c = w[:, multi], c[:, multi]
            wsum = w.sum(0)
            mean = (w[..., None] * c).sum(0) / wsum[:, None]
            var = (w * ((c - mean[None]) ** 2).sum(-1)).sum(0) / wsum
            return float(var.clamp_min(0).sqrt().mean())


def unproject_views(mesh: Mesh, views: Views, renderer: Any = None, base_colors: torch.Tensor | None = None,
                    **params) -> Mesh:
    """A copy of ``mesh`` with vertex colours unprojected from ``views``; ``params`` are the
    keyword parameters of :meth:`UnprojectionPlan.build` (``alpha_threshold``, ``erode_px``,
    ``min_cos``, ``cos_power``, ``depth_tol``, ``mode``).

    In mode "overwrite" ``base_colors`` defaults to the mesh's own vertex colours."""
    known = ("alpha_threshold", "erode_px", "min_cos", "cos_power", "depth_tol", "mode")
    unknown = set(params) - set(known)
    if unknown:
        raise InputError(f"unknown unprojection parameters {sorted(unknown)}; known: {sorted(known)}")
    plan = UnprojectionPlan.build(mesh, views.cameras, renderer, **params)
    if plan.mode == "overwrite" and base_colors is None:
        base_colors = mesh.vertex_colors
    colors = plan.colors(views.images, base_colors)
    return mesh.with_(vertex_colors=colors.clamp(0, 1))
