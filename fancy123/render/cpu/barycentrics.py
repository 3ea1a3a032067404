"""Perspective-correct barycentrics on the CPU (numba): the per-pixel formula the id search's
compaction evaluates (``bary_at``), and :class:`BaryFunction`, its gradient w.r.t. the clip
coordinates, a scatter over the foreground pixels.

The values equal ``reference.raster.perspective_barycentrics`` (tests check values and
gradients). Scatter-adds run in parallel over chunks of pixels, each with its own
accumulation buffer where chunks could write the same rows (no races, deterministic).
"""
from __future__ import annotations

import numba
import numpy as np
import torch
from numba import njit, prange


@njit(cache=True, inline="always")
def divmod_fast(a, b, inv_b):
    """(a // b, a % b) for 0 <= a < 2**40, b > 0, inv_b = 1.0 / b: a float multiply and one
    correction instead of a 64-bit integer division (tens of cycles, per pixel)."""
    q = np.int64(a * inv_b)
    r = a - q * b
    if r < 0:
        q -= 1
        r += b
    elif r >= b:
        q += 1
        r -= b
    return q, r


@njit(cache=True, inline="always")
def pixel_view_row_col(pix, height, width):
    """(view, row, col) of flat pixel index ``pix`` into (N, H, W)."""
    q, col = divmod_fast(pix, width, 1.0 / width)
    view, row = divmod_fast(q, height, 1.0 / height)
    return view, row, col


@njit(cache=True, inline="always")
def edge_rows(table, i0, i1, i2, px, py):
    """The rows ``a = x - px w`` and ``d = y - py w`` of the three corners (clip table rows
    i0, i1, i2) whose cross product gives the unnormalised barycentrics at NDC (px, py)."""
    return (table[i0, 0] - px * table[i0, 3], table[i1, 0] - px * table[i1, 3], table[i2, 0] - px * table[i2, 3],
            table[i0, 1] - py * table[i0, 3], table[i1, 1] - py * table[i1, 3], table[i2, 1] - py * table[i2, 3])


@njit(cache=True, inline="always")
def bary_at(table, i0, i1, i2, row, col, height, width):
    """Perspective-correct barycentrics and NDC depth of the pixel (row, col) on the triangle
    of table rows i0, i1, i2 (clip coordinates); see ``reference.raster.perspective_barycentrics``."""
    px = (2.0 * col + 1.0) * (1.0 / width) - 1.0
    py = 1.0 - (2.0 * row + 1.0) * (1.0 / height)
    a0, a1, a2, d0, d1, d2 = edge_rows(table, i0, i1, i2, px, py)
    u0 = a1 * d2 - a2 * d1
    u1 = a2 * d0 - a0 * d2
    u2 = a0 * d1 - a1 * d0
    s = u0 + u1 + u2
    if abs(s) > 1e-30:
        inv_s = 1.0 / s
        b0, b1, b2 = u0 * inv_s, u1 * inv_s, u2 * inv_s
    else:
        b0 = b1 = b2 = 1.0 / 3.0
    z = b0 * table[i0, 2] + b1 * table[i1, 2] + b2 * table[i2, 2]
    w = b0 * table[i0, 3] + b1 * table[i1, 3] + b2 * table[i2, 3]
    zn = z / w if abs(w) > 1e-12 else 1.0
    return b0, b1, b2, zn



def pixel_chunks(fg_pix: np.ndarray, pix_per_view: int, num_v: int, n_chunks: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Even split of the sorted foreground list into chunks for the backward scatters.

    Chunks get equal pixel counts (views differ a lot in coverage, so whole-view chunks leave a
    thread idle). Rows of a per-view table (n * V + v) are written by one chunk only, except in
    a view where a chunk starts inside the view before it ends: that chunk writes that view's
    rows to a private (V, 4) buffer, added afterwards.

    Returns bounds (K + 1,) int64, priv_view (K,) int64 (the view a chunk writes privately, -1
    for none) and priv_end (K,) int64 (where its private part of the pixels ends)."""
    p_total = fg_pix.shape[0]
    k = n_chunks or max(1, min(numba.get_num_threads(), p_total // 4096 + 1))
    bounds = np.linspace(0, p_total, k + 1).astype(np.int64)
    priv_view = np.full(k, -1, np.int64)
    priv_end = bounds[:-1].copy()
    for ch in range(1, k):
        lo = bounds[ch]
        if lo >= bounds[ch + 1]:
            continue
        view = int(fg_pix[lo]) // pix_per_view
        if int(fg_pix[lo - 1]) // pix_per_view == view:  # the previous chunk writes this view too
            priv_view[ch] = view
            priv_end[ch] = min(int(bounds[ch + 1]), int(np.searchsorted(fg_pix, (view + 1) * pix_per_view)))
    return bounds, priv_view, priv_end


@njit(parallel=True, cache=True)
def bary_bwd(table, vidx, fg_pix, height, width, bary, zndc, g_bary, g_zndc, has_gz,
              bounds, priv_view, priv_end, num_v):
    """Gradient (N * V, 4) of the barycentrics and NDC depth (``bary_at`` of each
    foreground pixel's triangle, vertices vidx (P, 3) of its view's rows n * V + v) w.r.t. table
    for upstream g_bary (P, 3) and, when ``has_gz``, g_zndc (P,); chunks and private views as
    :func:`pixel_chunks` gives them."""
    n_chunks = bounds.shape[0] - 1
    out = np.zeros((table.shape[0], 4), table.dtype)
    priv = np.zeros((n_chunks, num_v, 4), table.dtype)
    inv_w = 1.0 / width
    for ch in prange(n_chunks):
        for seg in range(2):  # the chunk's private part (if any), then the rest
            if seg == 0:
                if priv_view[ch] < 0:
                    continue
                lo, hi = bounds[ch], priv_end[ch]
                buf = priv[ch]
                off = priv_view[ch] * num_v
            else:
                lo, hi = priv_end[ch], bounds[ch + 1]
                buf = out
                off = 0
            prev = -1
            row = col = base = 0
            for p in range(lo, hi):
                pix = fg_pix[p]
                # foreground pixels are sorted: step along the row, a division only per new row
                if prev >= 0 and pix - prev < width - col:
                    col += pix - prev
                else:
                    view, row, col = pixel_view_row_col(pix, height, width)
                    base = view * num_v
                prev = pix
                px = (2.0 * col + 1.0) * inv_w - 1.0
                py = 1.0 - (2.0 * row + 1.0) / height
                i0, i1, i2 = base + vidx[p, 0], base + vidx[p, 1], base + vidx[p, 2]
                a0, a1, a2, d0, d1, d2 = edge_rows(table, i0, i1, i2, px, py)
                s = (a1 * d2 - a2 * d1) + (a2 * d0 - a0 * d2) + (a0 * d1 - a1 * d0)
                if abs(s) <= 1e-30:
                    continue
                j0, j1, j2 = i0 - off, i1 - off, i2 - off
                b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
                gb0, gb1, gb2 = g_bary[p, 0], g_bary[p, 1], g_bary[p, 2]
                gz = g_zndc[p] if has_gz else 0.0
                if gz != 0.0:
                    w = b0 * table[i0, 3] + b1 * table[i1, 3] + b2 * table[i2, 3]
                    if abs(w) > 1e-12:
                        # zndc = sum b z / sum b w
                        zn = zndc[p]
                        q = gz / w
                        gb0 += q * (table[i0, 2] - zn * table[i0, 3])
                        gb1 += q * (table[i1, 2] - zn * table[i1, 3])
                        gb2 += q * (table[i2, 2] - zn * table[i2, 3])
                        buf[j0, 2] += q * b0
                        buf[j1, 2] += q * b1
                        buf[j2, 2] += q * b2
                        buf[j0, 3] -= q * zn * b0
                        buf[j1, 3] -= q * zn * b1
                        buf[j2, 3] -= q * zn * b2
                # b = u / sum(u)
                dot = gb0 * b0 + gb1 * b1 + gb2 * b2
                inv_s = 1.0 / s
                gu0, gu1, gu2 = (gb0 - dot) * inv_s, (gb1 - dot) * inv_s, (gb2 - dot) * inv_s
                # u = a x d  ->  g_a = d x g_u, g_d = g_u x a
                ga0 = d1 * gu2 - d2 * gu1
                ga1 = d2 * gu0 - d0 * gu2
                ga2 = d0 * gu1 - d1 * gu0
                gd0 = gu1 * a2 - gu2 * a1
                gd1 = gu2 * a0 - gu0 * a2
                gd2 = gu0 * a1 - gu1 * a0
                buf[j0, 0] += ga0
                buf[j1, 0] += ga1
                buf[j2, 0] += ga2
                buf[j0, 1] += gd0
                buf[j1, 1] += gd1
                buf[j2, 1] += gd2
                buf[j0, 3] -= px * ga0 + py * gd0
                buf[j1, 3] -= px * ga1 + py * gd1
                buf[j2, 3] -= px * ga2 + py * gd2
    for ch in range(n_chunks):
        v = priv_view[ch]
        if v >= 0:
            for i in range(num_v):
                for c in range(4):
                    out[v * num_v + i, c] += priv[ch, i, c]
    return out


class BaryFunction(torch.autograd.Function):
    """(table (N * V, 4) clip coords, vidx (P, 3) vertex indices, fg_pix (P,) into (N, H, W))
    -> bary (P, 3), zndc (P,), whose values ``raster.compact_bary`` computed (``pre``); this
    adds their gradient."""

    @staticmethod
    def forward(ctx, table, vidx, fg_pix, height, width, pre, num_v):
        bary_t, zndc_t = pre
        ctx.save_for_backward(table, vidx, fg_pix, bary_t, zndc_t)
        ctx.hw = (height, width)
        ctx.num_v = num_v  # vertices per view (table rows n * V + v)
        return bary_t, zndc_t

    @staticmethod
    def backward(ctx, g_bary, g_zndc):
        table, vidx, fg_pix, bary, zndc = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None, None, None, None, None, None
        gb = torch.zeros_like(bary) if g_bary is None else g_bary.to(table.dtype).contiguous()
        has_gz = g_zndc is not None
        gz = g_zndc.to(table.dtype).contiguous() if has_gz else zndc
        t = table.detach().contiguous().numpy()
        fp = fg_pix.numpy()
        h, w = ctx.hw
        g = bary_bwd(t, vidx.numpy(), fp, h, w, bary.numpy(), zndc.numpy(), gb.numpy(), gz.numpy(), has_gz,
                      *pixel_chunks(fp, h * w, ctx.num_v), ctx.num_v)
        return torch.from_numpy(g), None, None, None, None, None, None



def foreground_barycentrics(table: torch.Tensor, vidx: torch.Tensor, fg_pix: torch.Tensor, height: int, width: int,
                            pre: tuple[torch.Tensor, torch.Tensor], num_v: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Barycentrics (P, 3) and NDC depth (P,) of the foreground pixels, differentiable w.r.t.
    ``table`` (N * V, 4) clip coordinates; ``pre`` holds their values from the compaction
    (``raster.compact_bary``); vidx (P, 3) int64 vertex indices, fg_pix (P,) int64 into N*H*W."""
    return BaryFunction.apply(table, vidx, fg_pix, height, width, pre, num_v)
