"""Silhouette coherence: how well a candidate input camera agrees with the backbone's MV views,
measured on whole outlines through the visual hull (no mesh, no texture).

Every ray through a silhouette's outline pixel must meet the object, so somewhere along it the
point must project inside every other silhouette. The *miss* of a ray is how far it stays from
that: the minimum over points along the ray of the largest distance, over the other images, from
the point's projection to their silhouette (0 inside). The cost of a candidate camera is the mean
squared miss, each capped at ``tangency.TRUNCATE``, over the input's outline rays (against the
MV silhouettes) and the MV views' outline rays (against the other views and the input at the
candidate camera). The epipolar tangency (:mod:`.tangency`) tests the same consistency at the
two frontier points of each pair only; here every outline point takes part, so a view's
misalignment averages out over the outline instead of deciding alone, and a candidate that
explains the frontier points but not the rest of the outline loses (measured: docs/fidelity.md).

Distances are in normalised device coordinates (units of half the image side) and come from a
Euclidean distance transform of each silhouette, computed once; the MV rays' points that lie
far outside the other views' silhouettes are dropped once, so each candidate costs a projection
and a bilinear lookup of a few thousand points per image.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ...cameras import Cameras
from .tangency import TRUNCATE, silhouette_outline

RAYS = 256     # outline rays per silhouette (an even subsample of its outline pixels)
SAMPLES = 48   # points per ray across the bounding sphere


def outside_distance(alpha: torch.Tensor) -> torch.Tensor:
    """(H, W) alpha -> (H, W) float32 distance (NDC, units of half the height) from each pixel to
    the nearest pixel of ``alpha > 0.5``; 0 inside (the whole image: no silhouette)."""
    from scipy.ndimage import distance_transform_edt

    mask = (alpha > 0.5).cpu().numpy()
    if not mask.any():
        return torch.full(alpha.shape, 2.0)
    return torch.from_numpy(distance_transform_edt(~mask) * (2.0 / alpha.shape[0])).float()


def _lookup(maps: torch.Tensor, ndc: torch.Tensor) -> torch.Tensor:
    """Bilinear values (K, P) of distance maps (K, H, W) at NDC points (K, P, 2) (x right, y up);
    beyond the image the border value plus the distance past the border."""
    grid = torch.stack([ndc[..., 0], -ndc[..., 1]], -1)[:, :, None]
    inside = F.grid_sample(maps[:, None], grid, mode="bilinear", padding_mode="border", align_corners=False)
    past = (ndc.abs() - 1).clamp_min(0).sum(-1)
    return inside[:, 0, :, 0] + past


def _project(full: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """NDC (K, P, 2) of homogeneous world points (P, 4) or (K, P, 4) under clip matrices (K, 4, 4)."""
    clip = points @ full.transpose(1, 2) if points.ndim == 3 else torch.einsum("kij,pj->kpi", full, points)
    return clip[..., :2] / clip[..., 3:4].clamp_min(1e-9)


def ray_points(full: torch.Tensor, ndc: torch.Tensor, radius: float, samples: int
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Points along the rays of cameras (clip matrices (N, 4, 4)) through NDC points (P, 2),
    ``samples`` evenly across the sphere of ``radius`` about the origin: homogeneous (N, P, S, 4)
    float32, and whether the ray meets the sphere (N, P) bool (perspective and orthographic)."""
    inv = torch.linalg.inv(full.double())
    ones = torch.ones(len(ndc), 1, dtype=torch.float64)
    near = torch.cat([ndc.double(), -ones, ones], -1) @ inv.transpose(1, 2)
    far = torch.cat([ndc.double(), ones, ones], -1) @ inv.transpose(1, 2)
    a, b = near[..., :3] / near[..., 3:], far[..., :3] / far[..., 3:]
    d = F.normalize(b - a, dim=-1)
    half_b = (a * d).sum(-1)
    disc = half_b.square() - (a.square().sum(-1) - radius ** 2)
    root = disc.clamp_min(0).sqrt()
    t = (-half_b - root)[..., None] + (2 * root)[..., None] * torch.linspace(0, 1, samples, dtype=torch.float64)
    pts = a[..., None, :] + t[..., None] * d[..., None, :]
    return torch.cat([pts, torch.ones_like(pts[..., :1])], -1).float(), disc > 0


class CoherenceScorer:
    """The silhouette coherence cost of candidate input cameras against the backbone's MV views.

    ``input_alpha``: (H, W) alpha of the input image; ``view_alpha``: (N_views, H', W') alpha of
    the MV images (holes filled: a hole would carve the hull), seen by ``view_cameras``;
    ``radius``: of a sphere about the origin holding the object (the rays are sampled across it).
    Views with an empty silhouette are left out (``views_used``)."""

    def __init__(self, input_alpha: torch.Tensor, view_alpha: torch.Tensor, view_cameras: Cameras,
                 radius: float, rays: int = RAYS, samples: int = SAMPLES):
        self.views_used = [k for k in range(len(view_alpha)) if bool((view_alpha[k] > 0.5).any())]
        self.input_outline = silhouette_outline(input_alpha, rays)
        self.input_dist = outside_distance(input_alpha)
        self.radius, self.samples = float(radius), int(samples)
        self.usable = len(self.input_outline) > 0 and len(self.views_used) > 0
        alpha = view_alpha[self.views_used]
        self.view_full = view_cameras.full_matrix.float().cpu()[self.views_used]
        self.view_dist = torch.stack([outside_distance(a) for a in alpha]) if self.views_used else None
        # each view's outline rays, with each point's distance to the other views' silhouettes;
        # points at TRUNCATE or more from them cannot lower a capped miss and are dropped
        self.points, self.others, self.ray_of, self.rays_per_view = [], [], [], []
        for k in range(len(self.views_used)):
            outline = silhouette_outline(alpha[k], rays)
            pts, meets = ray_points(self.view_full[k:k + 1], outline, self.radius, self.samples)
            pts = pts[0].reshape(-1, 4)
            rest = [j for j in range(len(self.views_used)) if j != k]
            if rest:
                other = _lookup(self.view_dist[rest], _project(self.view_full[rest], pts)).amax(0)
            else:
                other = torch.zeros(len(pts))
            ray = torch.arange(len(outline)).repeat_interleave(self.samples)
            keep = (other < TRUNCATE) & meets[0].repeat_interleave(self.samples)
            self.points.append(pts[keep])
            self.others.append(other[keep])
            self.ray_of.append(ray[keep])
            self.rays_per_view.append(len(outline))

    def cost(self, cams: Cameras, chunk: int = 64) -> np.ndarray:
        """(N,) mean capped squared miss over the input's and the views' outline rays, for
        candidate input cameras ``cams`` (N); ``TRUNCATE ** 2`` when the scorer is not usable."""
        n = len(cams)
        if not self.usable:
            return np.full(n, TRUNCATE ** 2)
        full = cams.full_matrix.float().cpu()
        out = []
        for i in range(0, n, chunk):
            f = full[i:i + chunk]
            m = len(f)
            # the input's rays against the views
            pts, meets = ray_points(f, self.input_outline, self.radius, self.samples)  # (m, P, S, 4)
            flat = pts.reshape(-1, 4)
            dist = _lookup(self.view_dist, _project(self.view_full, flat)).amax(0)
            miss = dist.reshape(pts.shape[:3]).amin(-1)
            miss = torch.where(meets, miss, torch.full_like(miss, TRUNCATE))
            total = miss.clamp_max(TRUNCATE).square().sum(-1)
            # the views' rays against the input at the candidate (the other views: precomputed);
            # a ray with no point near the other views' silhouettes misses by the cap
            for pts_k, other_k, ray_k, n_k in zip(self.points, self.others, self.ray_of, self.rays_per_view):
                best = torch.full((m, n_k), TRUNCATE)
                if len(pts_k):
                    d_in = _lookup(self.input_dist[None].expand(m, -1, -1), _project(f, pts_k))
                    val = torch.maximum(d_in, other_k[None]).clamp_max(TRUNCATE)
                    best = best.scatter_reduce(1, ray_k[None].expand(m, -1), val, reduce="amin")
                total = total + best.square().sum(-1)
            out.append(total)
        counted = len(self.input_outline) + sum(self.rays_per_view)
        return (torch.cat(out).double() / counted).numpy()


def mutual_cost(view_alpha: torch.Tensor, view_cameras: Cameras, radius: float) -> float:
    """The MV views' own coherence cost: the mean over views of each view's cost, at its known
    camera, against the others (NaN with fewer than two views). With the cameras right, what is
    left is the views' misalignment: the level below which a candidate's lower cost is luck."""
    costs = []
    for k in range(len(view_alpha)):
        rest = [j for j in range(len(view_alpha)) if j != k]
        if not rest:
            continue
        scorer = CoherenceScorer(view_alpha[k], view_alpha[rest], view_cameras[rest], radius)
        if scorer.usable:
            costs.append(float(scorer.cost(view_cameras[[k]])[0]))
    return float(np.mean(costs)) if costs else math.nan
