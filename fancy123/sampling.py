"""Bilinear sampling of image tables at point lists, with a fused CPU path.

The appearance enhancer looks up the same few point sets hundreds of times: the offset grids at
fixed positions (a fixed linear map) and the source images at the warped positions (gradient
to the positions only). ``torch.nn.functional.grid_sample`` does both, but its CPU backward is
a general kernel that dominated the enhancer's time; :func:`sample_points` is the same lookup
(``align_corners=False``, border padding) with a numba forward and backward on CPU tensors, and
:class:`FixedBilinear` precomputes the four taps of fixed positions once. CUDA tensors use
``grid_sample`` (tests check both paths agree).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from numba import njit, prange

from .render._kernels import divmod_fast


@njit(cache=True, inline="always")
def _taps(x, size):
    """Border-clamped bilinear taps along one axis of ``size`` samples at index-space x
    (integers are sample centres): (i0, i1, frac, inside) with inside False where clamped
    (the gradient is zero there, as in grid_sample)."""
    inside = True
    if x <= 0.0:  # grid_sample counts the border itself as outside for the gradient
        x = 0.0
        inside = False
    elif x >= size - 1:
        x = np.float64(size - 1)
        inside = False
    i0 = int(np.floor(x))
    f = x - i0
    i1 = min(i0 + 1, size - 1)
    return i0, i1, f, inside


@njit(parallel=True, cache=True)
def _sample_fwd(table, pos):
    n_views, c_dim, height, width = table.shape
    k_total = pos.shape[1]
    out = np.empty((n_views, k_total, c_dim), table.dtype)
    inv_k = 1.0 / k_total
    for t in prange(n_views * k_total):
        n, k = divmod_fast(t, k_total, inv_k)
        x0, x1, fx, _ = _taps(np.float64(pos[n, k, 0]), width)
        y0, y1, fy, _ = _taps(np.float64(pos[n, k, 1]), height)
        for c in range(c_dim):
            top = table[n, c, y0, x0] * (1.0 - fx) + table[n, c, y0, x1] * fx
            bot = table[n, c, y1, x0] * (1.0 - fx) + table[n, c, y1, x1] * fx
            out[n, k, c] = top * (1.0 - fy) + bot * fy
    return out


@njit(parallel=True, cache=True)
def _sample_bwd_pos(table, pos, g_out):
    n_views, c_dim, height, width = table.shape
    k_total = pos.shape[1]
    g_pos = np.zeros((n_views, k_total, 2), pos.dtype)
    inv_k = 1.0 / k_total
    for t in prange(n_views * k_total):
        n, k = divmod_fast(t, k_total, inv_k)
        x0, x1, fx, in_x = _taps(np.float64(pos[n, k, 0]), width)
        y0, y1, fy, in_y = _taps(np.float64(pos[n, k, 1]), height)
        gx = 0.0
        gy = 0.0
        for c in range(c_dim):
            g = g_out[n, k, c]
            if g == 0.0:
                continue
            v00, v01 = table[n, c, y0, x0], table[n, c, y0, x1]
            v10, v11 = table[n, c, y1, x0], table[n, c, y1, x1]
            gx += g * ((v01 - v00) * (1.0 - fy) + (v11 - v10) * fy)
            gy += g * ((v10 - v00) * (1.0 - fx) + (v11 - v01) * fx)
        g_pos[n, k, 0] = gx if in_x else 0.0
        g_pos[n, k, 1] = gy if in_y else 0.0
    return g_pos


class _SamplePoints(torch.autograd.Function):
    @staticmethod
    def forward(ctx, table, pos):
        t = table.detach().contiguous()
        p = pos.detach().contiguous()
        ctx.save_for_backward(t, p)
        return torch.from_numpy(_sample_fwd(t.numpy(), p.numpy()))

    @staticmethod
    def backward(ctx, g_out):
        t, p = ctx.saved_tensors
        if ctx.needs_input_grad[0]:
            raise NotImplementedError("sample_points: no gradient w.r.t. the table on the CPU path")
        g = _sample_bwd_pos(t.numpy(), p.numpy(), g_out.to(t.dtype).contiguous().numpy())
        return None, torch.from_numpy(g).to(p.dtype)


def sample_points(table: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of ``table`` at ``pos``, border padding.

    Args:
        table: (N, C, H, W) values; on CPU no gradient flows into it.
        pos: (N, K, 2) index-space positions (x = column, y = row; integers are pixel
            centres, i.e. a pixel-centre coordinate minus 0.5); differentiable.
    Returns:
        (N, K, C), as ``grid_sample(..., align_corners=False, padding_mode="border")``.
    """
    if table.ndim != 4 or pos.ndim != 3 or pos.shape[0] != table.shape[0] or pos.shape[-1] != 2:
        raise ValueError(f"sample_points needs table (N, C, H, W) and pos (N, K, 2), got "
                         f"{tuple(table.shape)} and {tuple(pos.shape)}")
    n, c, h, w = table.shape
    if pos.shape[1] == 0:
        return table.new_zeros(n, 0, c)
    if table.device.type == "cpu" and not table.requires_grad:
        return _SamplePoints.apply(table, pos)
    scale = torch.tensor([2.0 / w, 2.0 / h], dtype=pos.dtype, device=pos.device)
    grid = ((pos + 0.5) * scale - 1)[:, None]
    return F.grid_sample(table, grid.to(table.dtype), mode="bilinear", padding_mode="border",
                         align_corners=False)[:, :, 0].permute(0, 2, 1)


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
        n, k = self.shape
        if grids.device.type == "cpu":
            return _FixedBilinearFn.apply(grids, self.index, self.weight)
        c = grids.shape[-1]
        flat = grids.reshape(n, -1, c)
        taps = torch.gather(flat, 1, self.index.to(grids.device).view(n, k * 4, 1).expand(-1, -1, c))
        return (taps.view(n, k, 4, c) * self.weight.to(grids)[..., None]).sum(2)
