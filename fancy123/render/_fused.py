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


def _chunks(p: int) -> int:
    return max(1, min(numba.get_num_threads(), p // 4096 + 1))


# ----------------------------------------------------------------------------- barycentrics
@njit(parallel=True, cache=True)
def _bary_fwd(table, corner, fg_pix, height, width):
    p_total = corner.shape[0]
    bary = np.empty((p_total, 3), table.dtype)
    zndc = np.empty(p_total, table.dtype)
    for p in prange(p_total):
        pix = fg_pix[p]
        col = pix % width
        row = (pix // width) % height
        px = (2.0 * col + 1.0) / width - 1.0
        py = 1.0 - (2.0 * row + 1.0) / height
        i0, i1, i2 = corner[p, 0], corner[p, 1], corner[p, 2]
        a0 = table[i0, 0] - px * table[i0, 3]
        a1 = table[i1, 0] - px * table[i1, 3]
        a2 = table[i2, 0] - px * table[i2, 3]
        d0 = table[i0, 1] - py * table[i0, 3]
        d1 = table[i1, 1] - py * table[i1, 3]
        d2 = table[i2, 1] - py * table[i2, 3]
        u0 = a1 * d2 - a2 * d1
        u1 = a2 * d0 - a0 * d2
        u2 = a0 * d1 - a1 * d0
        s = u0 + u1 + u2
        if abs(s) > 1e-30:
            b0, b1, b2 = u0 / s, u1 / s, u2 / s
        else:
            b0 = b1 = b2 = 1.0 / 3.0
        bary[p, 0], bary[p, 1], bary[p, 2] = b0, b1, b2
        z = b0 * table[i0, 2] + b1 * table[i1, 2] + b2 * table[i2, 2]
        w = b0 * table[i0, 3] + b1 * table[i1, 3] + b2 * table[i2, 3]
        zndc[p] = z / w if abs(w) > 1e-12 else 1.0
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
    def forward(ctx, table, corner, fg_pix, height, width):
        t = table.detach().contiguous().numpy()
        c = corner.numpy()
        f = fg_pix.numpy()
        bary, zndc = _bary_fwd(t, c, f, height, width)
        bary_t, zndc_t = torch.from_numpy(bary), torch.from_numpy(zndc)
        ctx.save_for_backward(table, corner, fg_pix, bary_t, zndc_t)
        ctx.hw = (height, width)
        return bary_t, zndc_t

    @staticmethod
    def backward(ctx, g_bary, g_zndc):
        table, corner, fg_pix, bary, zndc = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None, None, None, None
        gb = torch.zeros_like(bary) if g_bary is None else g_bary.contiguous()
        gz = torch.zeros_like(zndc) if g_zndc is None else g_zndc.contiguous()
        t = table.detach().contiguous().numpy()
        g = _bary_bwd(t, corner.numpy(), fg_pix.numpy(), ctx.hw[0], ctx.hw[1], bary.numpy(), zndc.numpy(),
                      gb.to(table.dtype).numpy(), gz.to(table.dtype).numpy(), _chunks(corner.shape[0]))
        return torch.from_numpy(g), None, None, None, None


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
