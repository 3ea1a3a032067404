"""The warp fields: offset grids, their dense upsampling, the warp, and a fixed bilinear lookup.

One G x G x 2 offset grid ``F_k`` per MV image (pixels of the full-resolution view) is
upsampled bilinearly (align_corners=True) to a dense field ``d_k``; the warped image is
``I'_k(p) = I_k(p + d_k(p))`` (bilinear ``grid_sample``, border padding).

The optimisation evaluates the grids at the same ~200k points every iteration. With
``grid_sample`` that is a general kernel whose CPU backward (a scatter into a 20 x 20 grid) took
a third of the enhancer's time; the lookup is a fixed linear map, so :class:`FixedBilinear`
computes the four taps and weights once and each call is a gather (numba on CPU,
``torch.gather`` elsewhere) with a per-view scatter-add as its backward. (The image lookups at
the warped points stay with ``grid_sample``: a numba version was no faster.)
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from numba import njit, prange

from .config import AppearanceConfig


def grid_size(cfg: AppearanceConfig, res: int) -> int:
    """Nodes per side for a view of side ``res``: one node per ``grid_ref_res / grid`` px,
    at most ``grid`` (larger images are usually upsampled diffusion outputs whose misalignment
    is no finer than at the native size) and at least 4."""
    g = int(cfg.grid)
    return max(2, min(g, max(4, round(g * res / float(cfg.grid_ref_res)))))


def dense_field(fields: torch.Tensor, resolution: tuple[int, int]) -> torch.Tensor:
    """Bilinear (align_corners=True) upsampling of offset grids (N, G, G, 2) to (N, H, W, 2)."""
    return F.interpolate(fields.permute(0, 3, 1, 2), size=resolution, mode="bilinear",
                         align_corners=True).permute(0, 2, 3, 1)


def _pixel_grid(h: int, w: int, dtype, device) -> torch.Tensor:
    """(H, W, 2) normalised grid_sample coordinates (align_corners=False) of the pixel centres."""
    ys = (torch.arange(h, dtype=dtype, device=device) + 0.5) * (2.0 / h) - 1
    xs = (torch.arange(w, dtype=dtype, device=device) + 0.5) * (2.0 / w) - 1
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1)


def warp(images: torch.Tensor, fields: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """``I'(p) = I(p + d(p))``: images (N, C, H, W) warped by offset grids (N, G, G, 2) given in
    pixels of a view ``scale`` times larger (offsets are divided by ``scale``). Returns (N, C, H, W);
    differentiable w.r.t. both."""
    n, _, h, w = images.shape
    d = dense_field(fields, (h, w)) / scale
    base = _pixel_grid(h, w, images.dtype, images.device)
    grid = base[None] + d * torch.tensor([2.0 / w, 2.0 / h], dtype=images.dtype, device=images.device)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)


def smoothness(fields: torch.Tensor) -> torch.Tensor:
    """mean |F(i,j)-F(i+1,j)| + mean |F(i,j)-F(i,j+1)| of (N, G, G, 2) grids; a scalar."""
    return (fields[:, 1:] - fields[:, :-1]).abs().mean() + (fields[:, :, 1:] - fields[:, :, :-1]).abs().mean()


@njit(parallel=True, cache=True)
def _fixed_fwd(grids, index, weight):
    """grids (N, M, C) (M = G*G nodes), index/weight (N, K, 4) -> (N, K, C)."""
    n_views, k_total = index.shape[0], index.shape[1]
    c_dim = grids.shape[2]
    out = np.empty((n_views, k_total, c_dim), grids.dtype)
    for n in prange(n_views):
        for k in range(k_total):
            for c in range(c_dim):
                out[n, k, c] = (weight[n, k, 0] * grids[n, index[n, k, 0], c] + weight[n, k, 1] * grids[n, index[n, k, 1], c]
                                + weight[n, k, 2] * grids[n, index[n, k, 2], c] + weight[n, k, 3] * grids[n, index[n, k, 3], c])
    return out


@njit(parallel=True, cache=True)
def _fixed_bwd(g_out, index, weight, n_nodes):
    """Scatter of g_out (N, K, C) back to the nodes (N, M, C); views are disjoint, so one
    thread per view needs no private buffers."""
    n_views, k_total = index.shape[0], index.shape[1]
    c_dim = g_out.shape[2]
    g = np.zeros((n_views, n_nodes, c_dim), g_out.dtype)
    for n in prange(n_views):
        for k in range(k_total):
            for j in range(4):
                i = index[n, k, j]
                wj = weight[n, k, j]
                for c in range(c_dim):
                    g[n, i, c] += wj * g_out[n, k, c]
    return g


class _FixedBilinearFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx, grids, index, weight):
        n, m = grids.shape[0], grids.shape[1] * grids.shape[2]
        flat = grids.detach().reshape(n, m, grids.shape[3]).contiguous()
        w = weight.to(flat.dtype).contiguous()
        ctx.save_for_backward(index, w)
        ctx.grid_shape = tuple(grids.shape)
        return torch.from_numpy(_fixed_fwd(flat.numpy(), index.numpy(), w.numpy()))

    @staticmethod
    def backward(ctx, g_out):
        index, w = ctx.saved_tensors
        n, gh, gw, c = ctx.grid_shape
        g = _fixed_bwd(g_out.to(w.dtype).contiguous().numpy(), index.numpy(), w.numpy(), gh * gw)
        return torch.from_numpy(g).view(n, gh, gw, c), None, None


class FixedBilinear:
    """Bilinear lookup of (N, G, G, C) grids at fixed positions: a fixed linear map, so its
    four taps and weights are computed once and each call is a gather (its backward a small
    scatter-add, per view). Matches ``grid_sample(align_corners=True, padding_mode="border")``,
    whose CPU backward into a small grid is slow (it dominated the appearance loop).

    Args:
        pos: (N, K, 2) positions in grid index space (x, y), clamped to the grid.
        grid_size: G (nodes per side).
    """

    def __init__(self, pos: torch.Tensor, grid_size: int):
        n, k, _ = pos.shape
        g = int(grid_size)
        p = pos.detach().clamp(0, g - 1)
        i0 = p.floor().clamp(max=max(g - 2, 0)).long()
        f = p - i0
        x0, y0 = i0[..., 0], i0[..., 1]
        x1, y1 = (x0 + 1).clamp(max=g - 1), (y0 + 1).clamp(max=g - 1)
        fx, fy = f[..., 0], f[..., 1]
        self.index = torch.stack([y0 * g + x0, y0 * g + x1, y1 * g + x0, y1 * g + x1], -1).contiguous()  # (N, K, 4)
        self.weight = torch.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], -1).contiguous()
        self.shape = (n, k)

    def __call__(self, grids: torch.Tensor) -> torch.Tensor:
        """grids (N, G, G, C) -> (N, K, C), differentiable w.r.t. ``grids``."""
        return self.numba(grids) if grids.device.type == "cpu" else self.gather(grids)

    def numba(self, grids: torch.Tensor) -> torch.Tensor:
        """The CPU kernel (numba forward and backward)."""
        return _FixedBilinearFn.apply(grids, self.index, self.weight)

    def gather(self, grids: torch.Tensor) -> torch.Tensor:
        """The same in torch ops (any device)."""
        n, k = self.shape
        c = grids.shape[-1]
        flat = grids.reshape(n, -1, c)
        taps = torch.gather(flat, 1, self.index.to(grids.device).view(n, k * 4, 1).expand(-1, -1, c))
        return (taps.view(n, k, 4, c) * self.weight.to(grids)[..., None]).sum(2)
