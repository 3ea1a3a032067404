"""World points to clip coordinates for many cameras at once on the CPU (numba), the fast path
of :meth:`fancy123.cameras.Cameras.to_clip` for (P, 3) CPU points.

``matrices`` (N, 4, 4) applied to homogeneous points (P, 3) -> (N, P, 4), with the gradient
w.r.t. the points (a parallel loop) and the matrices (an einsum, for camera optimisation).
"""
from __future__ import annotations

import numpy as np
import torch
from numba import njit, prange


@njit(parallel=True, cache=True)
def _transform_fwd(matrices, points):
    """(N, 4, 4) @ [points (P, 3), 1] -> (N, P, 4)."""
    n_views, n_pts = matrices.shape[0], points.shape[0]
    out = np.empty((n_views, n_pts, 4), points.dtype)
    for p in prange(n_pts):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        for n in range(n_views):
            for c in range(4):
                out[n, p, c] = matrices[n, c, 0] * x + matrices[n, c, 1] * y + matrices[n, c, 2] * z + matrices[n, c, 3]
    return out


@njit(parallel=True, cache=True)
def _transform_bwd_points(matrices, g_out):
    """Gradient (P, 3) of :func:`_transform_fwd` w.r.t. the points for g_out (N, P, 4)."""
    n_views, n_pts = g_out.shape[0], g_out.shape[1]
    g = np.zeros((n_pts, 3), g_out.dtype)
    for p in prange(n_pts):
        # accumulated in the output (its dtype): float64 accumulators would convert every term
        for n in range(n_views):
            for c in range(4):
                gc = g_out[n, p, c]
                g[p, 0] += gc * matrices[n, c, 0]
                g[p, 1] += gc * matrices[n, c, 1]
                g[p, 2] += gc * matrices[n, c, 2]
    return g


class TransformFunction(torch.autograd.Function):
    """Homogeneous points for every matrix: (N, 4, 4), (P, 3) -> (N, P, 4), contiguous.

    torch's GEMM for this tall, three-deep product (plus the transpose to (N, P, 4)) takes
    about ten times as long on two cores as this loop does."""

    @staticmethod
    def forward(ctx, matrices, points):
        m = matrices.detach().contiguous()
        x = points.detach().contiguous()
        ctx.save_for_backward(m, x)
        return torch.from_numpy(_transform_fwd(m.numpy(), x.numpy()))

    @staticmethod
    def backward(ctx, g_out):
        m, x = ctx.saved_tensors
        g = g_out.contiguous()
        g_m = g_x = None
        if ctx.needs_input_grad[1]:
            g_x = torch.from_numpy(_transform_bwd_points(m.numpy(), g.numpy()))
        if ctx.needs_input_grad[0]:  # camera optimisation: sum_p g[n, p, c] [x_p, 1]_k
            xh = torch.cat([x, torch.ones_like(x[:, :1])], 1)
            g_m = torch.einsum("npc,pk->nck", g, xh)
        return g_m, g_x

