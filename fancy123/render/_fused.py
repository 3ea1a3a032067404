"""Fused CPU kernels (numba) with hand-written backward passes, used for CPU tensors where a
chain of small torch ops over every foreground pixel would dominate the render time.
CUDA tensors take the plain torch path in ``raster.py`` / ``ops.py`` instead; tests check that
both paths agree.

Scatter-adds in the backward passes run in parallel over chunks of pixels, each chunk with
its own accumulation buffer, summed at the end (no races, deterministic).
"""
from __future__ import annotations

import numba
import numpy as np
import torch
from numba import njit, prange

from ._kernels import bary_at


def _chunks(p: int) -> int:
    return max(1, min(numba.get_num_threads(), p // 4096 + 1))


# ----------------------------------------------------------------------------- barycentrics
@njit(parallel=True, cache=True)
def _bary_fwd(table, corner, fg_pix, height, width):
    p_total = corner.shape[0]
    bary = np.empty((p_total, 3), table.dtype)
    zndc = np.empty(p_total, table.dtype)
    for p in prange(p_total):
        b0, b1, b2, zn = bary_at(table, corner[p, 0], corner[p, 1], corner[p, 2], fg_pix[p], height, width)
        bary[p, 0], bary[p, 1], bary[p, 2] = b0, b1, b2
        zndc[p] = zn
    return bary, zndc


@njit(parallel=True, cache=True)
def _bary_bwd(table, corner, fg_pix, height, width, bary, zndc, g_bary, g_zndc, n_chunks):
    p_total = corner.shape[0]
    acc = np.zeros((n_chunks, table.shape[0], 4), table.dtype)
    step = (p_total + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        buf = acc[ch]
        for p in range(ch * step, min(p_total, (ch + 1) * step)):
            pix = fg_pix[p]
            col = pix % width
            row = (pix // width) % height
            px = (2.0 * col + 1.0) / width - 1.0
            py = 1.0 - (2.0 * row + 1.0) / height
            i = (corner[p, 0], corner[p, 1], corner[p, 2])
            a0 = table[i[0], 0] - px * table[i[0], 3]
            a1 = table[i[1], 0] - px * table[i[1], 3]
            a2 = table[i[2], 0] - px * table[i[2], 3]
            d0 = table[i[0], 1] - py * table[i[0], 3]
            d1 = table[i[1], 1] - py * table[i[1], 3]
            d2 = table[i[2], 1] - py * table[i[2], 3]
            s = (a1 * d2 - a2 * d1) + (a2 * d0 - a0 * d2) + (a0 * d1 - a1 * d0)
            if abs(s) <= 1e-30:
                continue
            b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
            w = b0 * table[i[0], 3] + b1 * table[i[1], 3] + b2 * table[i[2], 3]
            gb0, gb1, gb2 = g_bary[p, 0], g_bary[p, 1], g_bary[p, 2]
            gz = g_zndc[p]
            if gz != 0.0 and abs(w) > 1e-12:
                # zndc = sum b z / sum b w
                zn = zndc[p]
                gb0 += gz * (table[i[0], 2] - zn * table[i[0], 3]) / w
                gb1 += gz * (table[i[1], 2] - zn * table[i[1], 3]) / w
                gb2 += gz * (table[i[2], 2] - zn * table[i[2], 3]) / w
                for k in range(3):
                    buf[i[k], 2] += gz * bary[p, k] / w
                    buf[i[k], 3] -= gz * zn * bary[p, k] / w
            # b = u / sum(u)
            dot = gb0 * b0 + gb1 * b1 + gb2 * b2
            gu0, gu1, gu2 = (gb0 - dot) / s, (gb1 - dot) / s, (gb2 - dot) / s
            # u = a x d  ->  g_a = d x g_u, g_d = g_u x a
            ga0 = d1 * gu2 - d2 * gu1
            ga1 = d2 * gu0 - d0 * gu2
            ga2 = d0 * gu1 - d1 * gu0
            gd0 = gu1 * a2 - gu2 * a1
            gd1 = gu2 * a0 - gu0 * a2
            gd2 = gu0 * a1 - gu1 * a0
            buf[i[0], 0] += ga0
            buf[i[1], 0] += ga1
            buf[i[2], 0] += ga2
            buf[i[0], 1] += gd0
            buf[i[1], 1] += gd1
            buf[i[2], 1] += gd2
            buf[i[0], 3] -= px * ga0 + py * gd0
            buf[i[1], 3] -= px * ga1 + py * gd1
            buf[i[2], 3] -= px * ga2 + py * gd2
    return acc.sum(axis=0)


class BaryFunction(torch.autograd.Function):
    """(table (M, 4) clip coords, corner (P, 3) rows of table, fg_pix (P,)) -> bary (P, 3), zndc (P,)."""

    @staticmethod
    def forward(ctx, table, corner, fg_pix, height, width, pre=None):
        if pre is None:
            t = table.detach().contiguous().numpy()
            bary, zndc = _bary_fwd(t, corner.numpy(), fg_pix.numpy(), height, width)
            bary_t, zndc_t = torch.from_numpy(bary), torch.from_numpy(zndc)
        else:  # forward values already computed (``_kernels.compact_bary``)
            bary_t, zndc_t = pre
        ctx.save_for_backward(table, corner, fg_pix, bary_t, zndc_t)
        ctx.hw = (height, width)
        return bary_t, zndc_t

    @staticmethod
    def backward(ctx, g_bary, g_zndc):
        table, corner, fg_pix, bary, zndc = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None, None, None, None, None
        gb = torch.zeros_like(bary) if g_bary is None else g_bary.contiguous()
        gz = torch.zeros_like(zndc) if g_zndc is None else g_zndc.contiguous()
        t = table.detach().contiguous().numpy()
        g = _bary_bwd(t, corner.numpy(), fg_pix.numpy(), ctx.hw[0], ctx.hw[1], bary.numpy(), zndc.numpy(),
                      gb.to(table.dtype).numpy(), gz.to(table.dtype).numpy(), _chunks(corner.shape[0]))
        return torch.from_numpy(g), None, None, None, None, None


# ----------------------------------------------------------------------------- interpolation
@njit(parallel=True, cache=True)
def _interp_fwd(table, vidx, bary, fg_pix, n_pix):
    c_dim = table.shape[1]
    out = np.zeros((n_pix, c_dim), table.dtype)
    for p in prange(vidx.shape[0]):
        q = fg_pix[p]
        i0, i1, i2 = vidx[p, 0], vidx[p, 1], vidx[p, 2]
        b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
        for c in range(c_dim):
            out[q, c] = b0 * table[i0, c] + b1 * table[i1, c] + b2 * table[i2, c]
    return out


@njit(parallel=True, cache=True)
def _interp_bwd_table(g_out, vidx, bary, fg_pix, n_rows, n_chunks):
    c_dim = g_out.shape[1]
    p_total = vidx.shape[0]
    acc = np.zeros((n_chunks, n_rows, c_dim), g_out.dtype)
    step = (p_total + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        buf = acc[ch]
        for p in range(ch * step, min(p_total, (ch + 1) * step)):
            q = fg_pix[p]
            for k in range(3):
                b = bary[p, k]
                v = vidx[p, k]
                for c in range(c_dim):
                    buf[v, c] += b * g_out[q, c]
    return acc.sum(axis=0)


@njit(parallel=True, cache=True)
def _interp_bwd_bary(g_out, table, vidx, fg_pix):
    c_dim = table.shape[1]
    g = np.zeros((vidx.shape[0], 3), g_out.dtype)
    for p in prange(vidx.shape[0]):
        q = fg_pix[p]
        for k in range(3):
            v = vidx[p, k]
            s = 0.0
            for c in range(c_dim):
                s += g_out[q, c] * table[v, c]
            g[p, k] = s
    return g


class InterpolateFunction(torch.autograd.Function):
    """(table (M, C), vidx (P, 3) rows of table, bary (P, 3), fg_pix (P,), n_pix) -> (n_pix, C)
    dense, zeros where no foreground pixel writes."""

    @staticmethod
    def forward(ctx, table, vidx, bary, fg_pix, n_pix):
        dtype = torch.promote_types(table.dtype, bary.dtype)
        t = table.detach().to(dtype).contiguous()
        b = bary.detach().to(dtype).contiguous()
        out = torch.from_numpy(_interp_fwd(t.numpy(), vidx.numpy(), b.numpy(), fg_pix.numpy(), n_pix))
        ctx.save_for_backward(t, vidx, b, fg_pix)
        ctx.dtypes = (table.dtype, bary.dtype)
        return out

    @staticmethod
    def backward(ctx, g_out):
        t, vidx, b, fg_pix = ctx.saved_tensors
        g = g_out.to(t.dtype).contiguous().numpy()
        g_table = g_bary = None
        if ctx.needs_input_grad[0]:
            g_table = torch.from_numpy(_interp_bwd_table(g, vidx.numpy(), b.numpy(), fg_pix.numpy(), t.shape[0],
                                                         _chunks(vidx.shape[0]))).to(ctx.dtypes[0])
        if ctx.needs_input_grad[2]:
            g_bary = torch.from_numpy(_interp_bwd_bary(g, t.numpy(), vidx.numpy(), fg_pix.numpy())).to(ctx.dtypes[1])
        return g_table, None, g_bary, None, None


# ----------------------------------------------------------------------------- antialias search
@njit(parallel=True, cache=True)
def silhouette_masks(clip, faces, nbr):
    """(N, F) uint8: bit k set when edge k of the face is a silhouette in that view (boundary
    edge, neighbour facing the other way, or the face edge-on), from the sign of the
    homogeneous (x, y, w) determinant (valid for any w)."""
    n_views = clip.shape[0]
    n_faces = faces.shape[0]
    sign = np.empty((n_views, n_faces), np.int8)
    for t in prange(n_views * n_faces):
        n = t // n_faces
        f = t - n * n_faces
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0, w0 = clip[n, i0, 0], clip[n, i0, 1], clip[n, i0, 3]
        x1, y1, w1 = clip[n, i1, 0], clip[n, i1, 1], clip[n, i1, 3]
        x2, y2, w2 = clip[n, i2, 0], clip[n, i2, 1], clip[n, i2, 3]
        det = x0 * (y1 * w2 - y2 * w1) - y0 * (x1 * w2 - x2 * w1) + w0 * (x1 * y2 - x2 * y1)
        sign[n, f] = 1 if det > 0 else (-1 if det < 0 else 0)
    sil = np.zeros((n_views, n_faces), np.uint8)
    for t in prange(n_views * n_faces):
        n = t // n_faces
        f = t - n * n_faces
        bits = 0
        for k in range(3):
            g = nbr[f, k]
            if g < 0 or sign[n, f] == 0 or sign[n, g] != sign[n, f]:
                bits |= 1 << k
        sil[n, f] = bits
    return sil


@njit(parallel=True, cache=True)
def edge_search(tri_id, depth, clip, faces, sil, w_eps):
    """Silhouette crossings between each pixel and its right (dir 0) and lower (dir 1)
    neighbour. Returns per slot (pixel * 2 + dir): valid (bool), near pixel, far pixel and the
    edge's end points as flat (n * V + v) indices."""
    n_views, height, width = tri_id.shape
    num_v = clip.shape[1]
    n_slots = n_views * height * width * 2
    valid = np.zeros(n_slots, np.bool_)
    near_o = np.empty(n_slots, np.int64)
    far_o = np.empty(n_slots, np.int64)
    va_o = np.empty(n_slots, np.int64)
    vb_o = np.empty(n_slots, np.int64)
    for task in prange(n_views * height):
        n = task // height
        r = task - n * height
        for c in range(width):
            pa = (n * height + r) * width + c
            for direction in range(2):
                if direction == 0:
                    if c + 1 >= width:
                        continue
                    r2, c2 = r, c + 1
                else:
                    if r + 1 >= height:
                        continue
                    r2, c2 = r + 1, c
                ia = tri_id[n, r, c]
                ib = tri_id[n, r2, c2]
                if ia == ib:
                    continue
                pb = (n * height + r2) * width + c2
                if depth[n, r, c] <= depth[n, r2, c2]:
                    f, near, far = ia, pa, pb
                    rn, cn, rf, cf = r, c, r2, c2
                else:
                    f, near, far = ib, pb, pa
                    rn, cn, rf, cf = r2, c2, r, c
                bits = sil[n, f]
                if bits == 0:
                    continue  # interior triangle: no edge to blend across
                if (clip[n, faces[f, 0], 3] <= w_eps or clip[n, faces[f, 1], 3] <= w_eps
                        or clip[n, faces[f, 2], 3] <= w_eps):
                    continue
                # the pair's line: y = const for a horizontal pair, x = const for a vertical one
                ortho = (rn + 0.5) if direction == 0 else (cn + 0.5)
                along = (cn + 0.5) if direction == 0 else (rn + 0.5)
                step = (cf - cn) if direction == 0 else (rf - rn)
                best_t = 2.0
                best_k = -1
                for k in range(3):
                    if (bits >> k) & 1 == 0:
                        continue
                    va = faces[f, k]
                    vb = faces[f, (k + 1) % 3]
                    xa = (clip[n, va, 0] / clip[n, va, 3] + 1.0) * 0.5 * width
                    ya = (1.0 - clip[n, va, 1] / clip[n, va, 3]) * 0.5 * height
                    xb = (clip[n, vb, 0] / clip[n, vb, 3] + 1.0) * 0.5 * width
                    yb = (1.0 - clip[n, vb, 1] / clip[n, vb, 3]) * 0.5 * height
                    if direction == 0:
                        ua, oa, ub, ob = xa, ya, xb, yb
                    else:
                        ua, oa, ub, ob = ya, xa, yb, xb
                    if (oa - ortho >= 0.0) == (ob - ortho >= 0.0):
                        continue  # half-open: a vertex on the line counts once
                    u = ua + (ortho - oa) * (ub - ua) / (ob - oa)
                    t = (u - along) * step
                    if t >= 0.0 and t <= 1.0 and t < best_t:
                        best_t = t
                        best_k = k
                if best_k < 0:
                    continue
                s = pa * 2 + direction
                valid[s] = True
                near_o[s] = near
                far_o[s] = far
                va_o[s] = n * num_v + faces[f, best_k]
                vb_o[s] = n * num_v + faces[f, (best_k + 1) % 3]
    return valid, near_o, far_o, va_o, vb_o


# ----------------------------------------------------------------------------- foreground-only interpolation
@njit(parallel=True, cache=True)
def _interp_fg_fwd(table, vidx, bary):
    c_dim = table.shape[1]
    out = np.empty((vidx.shape[0], c_dim), table.dtype)
    for p in prange(vidx.shape[0]):
        i0, i1, i2 = vidx[p, 0], vidx[p, 1], vidx[p, 2]
        b0, b1, b2 = bary[p, 0], bary[p, 1], bary[p, 2]
        for c in range(c_dim):
            out[p, c] = b0 * table[i0, c] + b1 * table[i1, c] + b2 * table[i2, c]
    return out


@njit(parallel=True, cache=True)
def _interp_fg_bwd(g_out, table, vidx, bary, n_rows, n_chunks, want_table, want_bary):
    c_dim = g_out.shape[1]
    p_total = vidx.shape[0]
    acc = np.zeros((n_chunks if want_table else 0, n_rows, c_dim), g_out.dtype)
    g_bary = np.zeros((p_total if want_bary else 0, 3), g_out.dtype)
    step = (p_total + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        for p in range(ch * step, min(p_total, (ch + 1) * step)):
            for k in range(3):
                v = vidx[p, k]
                if want_table:
                    b = bary[p, k]
                    for c in range(c_dim):
                        acc[ch, v, c] += b * g_out[p, c]
                if want_bary:
                    s = 0.0
                    for c in range(c_dim):
                        s += g_out[p, c] * table[v, c]
                    g_bary[p, k] = s
    return acc.sum(axis=0), g_bary


class InterpFgFunction(torch.autograd.Function):
    """(table (M, C), vidx (P, 3) rows of table, bary (P, 3)) -> (P, C) at the foreground pixels."""

    @staticmethod
    def forward(ctx, table, vidx, bary):
        dtype = torch.promote_types(table.dtype, bary.dtype)
        t = table.detach().to(dtype).contiguous()
        b = bary.detach().to(dtype).contiguous()
        ctx.save_for_backward(t, vidx, b)
        ctx.dtypes = (table.dtype, bary.dtype)
        return torch.from_numpy(_interp_fg_fwd(t.numpy(), vidx.numpy(), b.numpy()))

    @staticmethod
    def backward(ctx, g_out):
        t, vidx, b = ctx.saved_tensors
        want_t, want_b = ctx.needs_input_grad[0], ctx.needs_input_grad[2]
        if not (want_t or want_b):
            return None, None, None
        g_t, g_b = _interp_fg_bwd(g_out.to(t.dtype).contiguous().numpy(), t.numpy(), vidx.numpy(), b.numpy(),
                                  t.shape[0], _chunks(vidx.shape[0]), want_t, want_b)
        return (torch.from_numpy(g_t).to(ctx.dtypes[0]) if want_t else None, None,
                torch.from_numpy(g_b).to(ctx.dtypes[1]) if want_b else None)


# ----------------------------------------------------------------------------- antialias blend
@njit(cache=True)
def _aa_apply(img, near, far, t):
    """In place: move each pair's colours toward each other by the box-filter weight of the
    crossing fraction t (see ``antialias``). Returns the pre-blend differences (Q, C)."""
    q_total = near.shape[0]
    c_dim = img.shape[1]
    delta = np.empty((q_total, c_dim), img.dtype)
    for q in range(q_total):
        for c in range(c_dim):
            delta[q, c] = img[near[q], c] - img[far[q], c]
    for q in range(q_total):
        tq = t[q]
        if tq >= 0.5:  # t = 0.5 (edge on the pixel boundary) belongs to the far side
            wf = tq - 0.5
            for c in range(c_dim):
                img[far[q], c] += delta[q, c] * wf
        else:
            wn = 0.5 - tq
            for c in range(c_dim):
                img[near[q], c] -= delta[q, c] * wn
    return delta


@njit(cache=True)
def _aa_grads(g_out, near, far, t, delta):
    """Per pair: G (Q, C), the gradient the near pixel's input gains (the far one's loses it),
    and g_t (Q,)."""
    q_total = near.shape[0]
    c_dim = g_out.shape[1]
    big_g = np.empty((q_total, c_dim), g_out.dtype)
    g_t = np.empty(q_total, g_out.dtype)
    for q in range(q_total):
        tq = t[q]
        far_side = tq >= 0.5
        wf = tq - 0.5 if far_side else 0.0
        wn = 0.0 if far_side else 0.5 - tq
        s = 0.0
        for c in range(c_dim):
            gf = g_out[far[q], c]
            gn = g_out[near[q], c]
            big_g[q, c] = gf * wf - gn * wn
            s += delta[q, c] * (gf if far_side else gn)
        g_t[q] = s
    return big_g, g_t


@njit(cache=True)
def _scatter_pair_grads(g_img, near, far, big_g, rows):
    """g_img[rows[near]] += G, g_img[rows[far]] -= G (rows: pixel -> row of g_img, -1 = none;
    only the first g_img.shape[1] channels)."""
    c_dim = g_img.shape[1]
    for q in range(near.shape[0]):
        a = rows[near[q]]
        b = rows[far[q]]
        for c in range(c_dim):
            if a >= 0:
                g_img[a, c] += big_g[q, c]
            if b >= 0:
                g_img[b, c] -= big_g[q, c]


class AntialiasFunction(torch.autograd.Function):
    """(color (n_pix, C) dense, t (Q,), near, far) -> antialiased (n_pix, C)."""

    @staticmethod
    def forward(ctx, color, t, near, far):
        out = color.detach().contiguous().clone()
        tt = t.detach().to(out.dtype).contiguous()
        delta = _aa_apply(out.numpy(), near.numpy(), far.numpy(), tt.numpy())
        ctx.save_for_backward(near, far, tt, torch.from_numpy(delta))
        ctx.t_dtype = t.dtype
        return out

    @staticmethod
    def backward(ctx, g_out):
        near, far, tt, delta = ctx.saved_tensors
        g = g_out.to(delta.dtype).contiguous()
        big_g, g_t = _aa_grads(g.numpy(), near.numpy(), far.numpy(), tt.numpy(), delta.numpy())
        g_color = None
        if ctx.needs_input_grad[0]:
            g_color = g.clone()
            rows = np.arange(g_color.shape[0], dtype=np.int64)
            _scatter_pair_grads(g_color.numpy(), near.numpy(), far.numpy(), big_g, rows)
        g_tt = torch.from_numpy(g_t).to(ctx.t_dtype) if ctx.needs_input_grad[1] else None
        return g_color, g_tt, None, None


@njit(parallel=True, cache=True)
def _composite_fwd(fg_col, fg_pix, n_pix, bg):
    """Dense (n_pix, C + 1): (bg, 0) on background, (colour, 1) on the foreground pixels."""
    c_dim = fg_col.shape[1]
    out = np.empty((n_pix, c_dim + 1), fg_col.dtype)
    for i in prange(n_pix):
        for c in range(c_dim):
            out[i, c] = bg[c]
        out[i, c_dim] = 0.0
    for p in prange(fg_pix.shape[0]):
        q = fg_pix[p]
        for c in range(c_dim):
            out[q, c] = fg_col[p, c]
        out[q, c_dim] = 1.0
    return out


@njit(parallel=True, cache=True)
def _gather_rows(g, idx, c_dim):
    out = np.empty((idx.shape[0], c_dim), g.dtype)
    for p in prange(idx.shape[0]):
        for c in range(c_dim):
            out[p, c] = g[idx[p], c]
    return out


class CompositeAAFunction(torch.autograd.Function):
    """Foreground colours (P, C) -> RGBA-like (n_pix, C + 1): colours with alpha 1 on the
    foreground over (bg, 0), then (when near/far are given) the antialias blend with crossing
    fractions t (Q,). One dense image is written and read; gradients go to the foreground
    colours and t."""

    @staticmethod
    def forward(ctx, fg_col, t, fg_pix, n_pix, bg, near, far, pix_row):
        col = fg_col.detach().contiguous()
        out = _composite_fwd(col.numpy(), fg_pix.numpy(), n_pix, bg.to(col.dtype).numpy())
        tt = t.detach().to(col.dtype).contiguous()
        delta = _aa_apply(out, near.numpy(), far.numpy(), tt.numpy())
        ctx.save_for_backward(fg_pix, near, far, tt, torch.from_numpy(delta), pix_row)
        ctx.dtypes = (fg_col.dtype, t.dtype)
        ctx.c_dim = col.shape[1]
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, g_out):
        fg_pix, near, far, tt, delta, pix_row = ctx.saved_tensors
        g = g_out.to(delta.dtype).contiguous().numpy()
        big_g, g_t = _aa_grads(g, near.numpy(), far.numpy(), tt.numpy(), delta.numpy())
        g_col = None
        if ctx.needs_input_grad[0]:
            g_fg = _gather_rows(g, fg_pix.numpy(), ctx.c_dim)
            _scatter_pair_grads(g_fg, near.numpy(), far.numpy(), big_g, pix_row.numpy())
            g_col = torch.from_numpy(g_fg).to(ctx.dtypes[0])
        g_tt = torch.from_numpy(g_t).to(ctx.dtypes[1]) if ctx.needs_input_grad[1] else None
        return g_col, g_tt, None, None, None, None, None, None


# ----------------------------------------------------------------------------- texture (no gradient)
@njit(parallel=True, cache=True)
def texture_bilinear(tex, uv, wrap):
    """Bilinear lookup of tex (Ht, Wt, C) at uv (P, 2) (``ops.texture``'s convention), forward
    only: used where no gradient is needed."""
    ht, wt, c_dim = tex.shape
    out = np.empty((uv.shape[0], c_dim), tex.dtype)
    for p in prange(uv.shape[0]):
        x = uv[p, 0] * wt - 0.5
        y = (1.0 - uv[p, 1]) * ht - 0.5
        x0f = np.floor(x)
        y0f = np.floor(y)
        fx = x - x0f
        fy = y - y0f
        x0 = np.int64(x0f)
        y0 = np.int64(y0f)
        if wrap:
            xa, xb = x0 % wt, (x0 + 1) % wt
            ya, yb = y0 % ht, (y0 + 1) % ht
        else:
            xa, xb = min(max(x0, 0), wt - 1), min(max(x0 + 1, 0), wt - 1)
            ya, yb = min(max(y0, 0), ht - 1), min(max(y0 + 1, 0), ht - 1)
        for c in range(c_dim):
            top = tex[ya, xa, c] * (1 - fx) + tex[ya, xb, c] * fx
            bottom = tex[yb, xa, c] * (1 - fx) + tex[yb, xb, c] * fx
            out[p, c] = top * (1 - fy) + bottom * fy
    return out
