"""Barycentric interpolation at the foreground pixels on the CPU (numba):
:class:`InterpFgFunction`, ``sum_j bary[p, j] * table[vidx[p, j]]`` with its gradient w.r.t.
the table and the barycentrics (torch's einsum lowers this to 100k-batch 3x3 matrix
products; ``reference.interpolate`` is the plain torch form).

The table's gradient is scattered in parallel over chunks of points, each chunk with its own
accumulation buffer, summed at the end (no races, deterministic).
"""
from __future__ import annotations

import numba
import numpy as np
import torch
from numba import njit, prange


def scatter_chunks(p: int) -> int:
    """How many chunks (private buffers) a backward scatter over ``p`` points uses."""
    return max(1, min(numba.get_num_threads(), p // 4096 + 1))


@njit(cache=True)
def sum_buffers(acc):
    """acc (K, M, C) -> (M, C) summed over K (numba's ``sum(axis=0)`` is several times slower)."""
    k_total, m_rows, c_dim = acc.shape
    if k_total == 0:
        return np.zeros((m_rows, c_dim), acc.dtype)
    out = acc[0].copy()
    for k in range(1, k_total):
        for i in range(m_rows):
            for c in range(c_dim):
                out[i, c] += acc[k, i, c]
    return out



@njit(parallel=True, cache=True)
def interp_fg_fwd(table, vidx, bary):
    """out (P, C) = sum_j bary[p, j] table[vidx[p, j]] for table (M, C), vidx (P, 3), bary (P, 3)."""
    c_dim = table.shape[1]
    out = np.empty((vidx.shape[0], c_dim), table.dtype)
    for p in prange(vidx.shape[0]):
        i0, i1, i2 = vidx[p, 0], vidx[p, 1], vidx[p, 2]
        b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
        for c in range(c_dim):
            out[p, c] = b0 * table[i0, c] + b1 * table[i1, c] + b2 * table[i2, c]
    return out


@njit(parallel=True, cache=True)
def interp_fg_bwd(g_out, table, vidx, bary, n_rows, n_chunks, want_table, want_bary):
    """Gradients of :func:`interp_fg_fwd` for g_out (P, C): w.r.t. the table (n_rows, C) when
    ``want_table`` (scattered by ``n_chunks`` chunks into private buffers, then summed) and
    w.r.t. bary (P, 3) when ``want_bary`` (else empty arrays)."""
    c_dim = g_out.shape[1]
    p_total = vidx.shape[0]
    acc = np.zeros((n_chunks if want_table else 0, n_rows, c_dim), g_out.dtype)
    g_bary = np.empty((p_total if want_bary else 0, 3), g_out.dtype)
    step = (p_total + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        buf = acc[ch] if want_table else np.zeros((0, c_dim), g_out.dtype)
        for p in range(ch * step, min(p_total, (ch + 1) * step)):
            # the three corners in one loop over channels (one pass over g_out's row)
            v0, v1, v2 = vidx[p, 0], vidx[p, 1], vidx[p, 2]
            if c_dim == 3:  # RGB, unrolled: a loop of unknown length costs several times more
                g0, g1, g2 = g_out[p, 0], g_out[p, 1], g_out[p, 2]
                if want_table:
                    b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
                    buf[v0, 0] += b0 * g0
                    buf[v0, 1] += b0 * g1
                    buf[v0, 2] += b0 * g2
                    buf[v1, 0] += b1 * g0
                    buf[v1, 1] += b1 * g1
                    buf[v1, 2] += b1 * g2
                    buf[v2, 0] += b2 * g0
                    buf[v2, 1] += b2 * g1
                    buf[v2, 2] += b2 * g2
                if want_bary:
                    g_bary[p, 0] = g0 * table[v0, 0] + g1 * table[v0, 1] + g2 * table[v0, 2]
                    g_bary[p, 1] = g0 * table[v1, 0] + g1 * table[v1, 1] + g2 * table[v1, 2]
                    g_bary[p, 2] = g0 * table[v2, 0] + g1 * table[v2, 1] + g2 * table[v2, 2]
                continue
            if want_table:
                b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
                for c in range(c_dim):
                    gc = g_out[p, c]
                    buf[v0, c] += b0 * gc
                    buf[v1, c] += b1 * gc
                    buf[v2, c] += b2 * gc
            if want_bary:
                # accumulated in g_bary itself (its dtype, as torch would): float64 locals
                # would convert every product
                g_bary[p, 0] = g_bary[p, 1] = g_bary[p, 2] = 0
                for c in range(c_dim):
                    gc = g_out[p, c]
                    g_bary[p, 0] += gc * table[v0, c]
                    g_bary[p, 1] += gc * table[v1, c]
                    g_bary[p, 2] += gc * table[v2, c]
    return sum_buffers(acc), g_bary


class InterpFgFunction(torch.autograd.Function):
    """(table (M, C), vidx (P, 3) rows of table, bary (P, 3)) -> (P, C) at the foreground pixels."""

    @staticmethod
    def forward(ctx, table, vidx, bary):
        dtype = torch.promote_types(table.dtype, bary.dtype)
        t = table.detach().to(dtype).contiguous()
        b = bary.detach().to(dtype).contiguous()
        ctx.save_for_backward(t, vidx, b)
        ctx.dtypes = (table.dtype, bary.dtype)
        return torch.from_numpy(interp_fg_fwd(t.numpy(), vidx.numpy(), b.numpy()))

    @staticmethod
    def backward(ctx, g_out):
        t, vidx, b = ctx.saved_tensors
        want_t, want_b = ctx.needs_input_grad[0], ctx.needs_input_grad[2]
        if not (want_t or want_b):
            return None, None, None
        g_t, g_b = interp_fg_bwd(g_out.to(t.dtype).contiguous().numpy(), t.numpy(), vidx.numpy(), b.numpy(),
                                  t.shape[0], scatter_chunks(vidx.shape[0]), want_t, want_b)
        return (torch.from_numpy(g_t).to(ctx.dtypes[0]) if want_t else None, None,
                torch.from_numpy(g_b).to(ctx.dtypes[1]) if want_b else None)



def interpolate_fg(table: torch.Tensor, vidx: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
    """``sum_j bary[p, j] * table[vidx[p, j]]``: table (M, C), vidx (P, 3) int64 rows of table,
    bary (P, 3) -> (P, C) in the promoted dtype, differentiable w.r.t. table and bary."""
    return InterpFgFunction.apply(table, vidx, bary)
