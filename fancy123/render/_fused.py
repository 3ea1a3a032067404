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

from ._kernels import edge_rows, pixel_view_row_col


def _chunks(p: int) -> int:
    return max(1, min(numba.get_num_threads(), p // 4096 + 1))


# ----------------------------------------------------------------------------- clip coordinates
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


# ----------------------------------------------------------------------------- barycentrics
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
def _bary_bwd(table, vidx, fg_pix, height, width, bary, zndc, g_bary, g_zndc, has_gz,
              bounds, priv_view, priv_end, num_v):
    """Gradient (N * V, 4) of the barycentrics and NDC depth (``_kernels.bary_at`` of each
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
    -> bary (P, 3), zndc (P,), whose values ``_kernels.compact_bary`` computed (``pre``); this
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
        g = _bary_bwd(t, vidx.numpy(), fp, h, w, bary.numpy(), zndc.numpy(), gb.numpy(), gz.numpy(), has_gz,
                      *pixel_chunks(fp, h * w, ctx.num_v), ctx.num_v)
        return torch.from_numpy(g), None, None, None, None, None, None


# ----------------------------------------------------------------------------- antialias search
@njit(parallel=True, cache=True)
def silhouette_masks(clip, faces, nbr):
    """(N, F) uint8: bit k set when edge k of the face is a silhouette in that view (boundary
    edge, neighbour facing the other way, or the face edge-on), from the sign of the
    homogeneous (x, y, w) determinant (valid for any w)."""
    n_views = clip.shape[0]
    n_faces = faces.shape[0]
    sign = np.empty((n_views, n_faces), np.int8)
    for f in prange(n_faces):  # views inside: no integer division per (view, face)
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        for n in range(n_views):
            x0, y0, w0 = clip[n, i0, 0], clip[n, i0, 1], clip[n, i0, 3]
            x1, y1, w1 = clip[n, i1, 0], clip[n, i1, 1], clip[n, i1, 3]
            x2, y2, w2 = clip[n, i2, 0], clip[n, i2, 1], clip[n, i2, 3]
            det = x0 * (y1 * w2 - y2 * w1) - y0 * (x1 * w2 - x2 * w1) + w0 * (x1 * y2 - x2 * y1)
            sign[n, f] = 1 if det > 0 else (-1 if det < 0 else 0)
    sil = np.zeros((n_views, n_faces), np.uint8)
    for f in prange(n_faces):
        for n in range(n_views):
            bits = 0
            s_f = sign[n, f]
            for k in range(3):
                g = nbr[f, k]
                if g < 0 or s_f == 0 or sign[n, g] != s_f:
                    bits |= 1 << k
            sil[n, f] = bits
    return sil


@njit(cache=True, inline="always")
def _pair_code(depth, clip, faces, sil, w_eps, n, r, c, r2, c2, ia, ib, direction, height, width):
    """The entry of :func:`edge_search_mark` for the pixel pair (r, c), (r2, c2) of view n with
    different ids ia, ib, or -1 when no silhouette edge of the nearer pixel's face crosses
    the segment between their centres."""
    near_is_b = not (depth[n, r, c] <= depth[n, r2, c2])
    if near_is_b:
        f, rn, cn, rf, cf = ib, r2, c2, r, c
    else:
        f, rn, cn, rf, cf = ia, r, c, r2, c2
    if f < 0:
        return -1  # both background cannot differ; a background pixel is never nearer
    bits = sil[n, f]
    if bits == 0:
        return -1  # interior triangle: no edge to blend across
    if (clip[n, faces[f, 0], 3] <= w_eps or clip[n, faces[f, 1], 3] <= w_eps
            or clip[n, faces[f, 2], 3] <= w_eps):
        return -1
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
        return -1
    return (c * 2 + direction) * 8 + best_k + (4 if near_is_b else 0)


@njit(parallel=True, cache=True)
def edge_search_mark(tri_id, depth, clip, faces, sil, w_eps):
    """First pass of the edge search: the silhouette crossing between each pixel and its right
    (dir 0) and lower (dir 1) neighbour.

    Returns entries (N*H, 2W) int32, of which the first count[row] of each image row are used
    (the rest is never written, so it costs no memory traffic): ``(c * 2 + dir) * 8 + code``
    in slot order, code = the crossing edge k (0-2) of the nearer pixel's face, plus 4 when
    the nearer pixel is the neighbour; and count (N*H,).
    """
    n_views, height, width = tri_id.shape
    entries = np.empty((n_views * height, 2 * width), np.int32)
    count = np.zeros(n_views * height, np.int64)
    for task in prange(n_views * height):
        n = task // height
        r = task - n * height
        down = r + 1 < height
        k_row = 0
        # a pair can blend only when one side is on a silhouette triangle: each pixel's flag is
        # looked up once and carried to the next column (most pairs fail this test)
        ia = tri_id[n, r, 0]
        sa = ia >= 0 and sil[n, ia] != 0
        for c in range(width):
            if c + 1 < width:
                ib = tri_id[n, r, c + 1]
                sb = ib >= 0 and sil[n, ib] != 0
            else:
                ib, sb = ia, False
            if (sa or sb) and ia != ib:
                e = _pair_code(depth, clip, faces, sil, w_eps, n, r, c, r, c + 1, ia, ib, 0, height, width)
                if e >= 0:
                    entries[task, k_row] = e
                    k_row += 1
            if down:
                i_dn = tri_id[n, r + 1, c]
                if i_dn != ia and (sa or (i_dn >= 0 and sil[n, i_dn] != 0)):
                    e = _pair_code(depth, clip, faces, sil, w_eps, n, r, c, r + 1, c, ia, i_dn, 1, height, width)
                    if e >= 0:
                        entries[task, k_row] = e
                        k_row += 1
            ia, sa = ib, sb
        count[task] = k_row
    return entries, count


@njit(parallel=True, cache=True)
def edge_search_fill(entries, count, tri_id, fg_pix, faces, num_v):
    """Second pass: the crossings of ``edge_search_mark`` in slot order, as the
    :class:`~fancy123.render.antialias.EdgeCrossings` fields: near, far (flat pixels), va, vb
    (flat n * V + v), horizontal (bool), ortho, along (pixel units), step (+-1), and near_fg,
    far_fg (the pixels' rows in the sorted foreground list ``fg_pix``, -1 on background) (Q,)."""
    n_views, height, width = tri_id.shape
    n_rows = n_views * height
    p_total = fg_pix.shape[0]
    off = np.zeros(n_rows + 1, np.int64)
    off[1:] = np.cumsum(count)
    q_total = off[n_rows]
    near_o = np.empty(q_total, np.int64)
    far_o = np.empty(q_total, np.int64)
    va_o = np.empty(q_total, np.int64)
    vb_o = np.empty(q_total, np.int64)
    hz_o = np.empty(q_total, np.bool_)
    ortho_o = np.empty(q_total, np.float64)
    along_o = np.empty(q_total, np.float64)
    step_o = np.empty(q_total, np.float64)
    near_fg = np.empty(q_total, np.int64)
    far_fg = np.empty(q_total, np.int64)
    for task in prange(n_rows):
        k_row = count[task]
        if k_row == 0:
            continue
        n = task // height
        r = task - n * height
        row_pix = task * width  # flat index of (n, r, 0)
        # walk the sorted foreground list along rows r and r + 1 as the columns increase
        pa_fg = np.searchsorted(fg_pix, row_pix)
        pb_fg = np.searchsorted(fg_pix, row_pix + width)
        q = off[task]
        for j in range(k_row):
            e = entries[task, j]
            code = e & 7
            slot = e >> 3
            c = slot >> 1
            direction = slot & 1
            k = code & 3
            pa = row_pix + c
            if direction == 0:
                r2, c2, pb = r, c + 1, pa + 1
            else:
                r2, c2, pb = r + 1, c, pa + width
            while pa_fg < p_total and fg_pix[pa_fg] < pa:
                pa_fg += 1
            row_a = pa_fg if pa_fg < p_total and fg_pix[pa_fg] == pa else -1
            if direction == 0:
                i = pa_fg + (1 if row_a >= 0 else 0)
                row_b = i if i < p_total and fg_pix[i] == pb else -1
            else:
                while pb_fg < p_total and fg_pix[pb_fg] < pb:
                    pb_fg += 1
                row_b = pb_fg if pb_fg < p_total and fg_pix[pb_fg] == pb else -1
            if code >= 4:
                near, far, rn, cn = pb, pa, r2, c2
                near_fg[q], far_fg[q] = row_b, row_a
                f = tri_id[n, r2, c2]
            else:
                near, far, rn, cn = pa, pb, r, c
                near_fg[q], far_fg[q] = row_a, row_b
                f = tri_id[n, r, c]
            near_o[q] = near
            far_o[q] = far
            va_o[q] = n * num_v + faces[f, k]
            vb_o[q] = n * num_v + faces[f, (k + 1) % 3]
            hz_o[q] = direction == 0
            ortho_o[q] = (rn + 0.5) if direction == 0 else (cn + 0.5)
            along_o[q] = (cn + 0.5) if direction == 0 else (rn + 0.5)
            step_o[q] = (-1.0 if code >= 4 else 1.0)
            q += 1
    return near_o, far_o, va_o, vb_o, hz_o, ortho_o, along_o, step_o, near_fg, far_fg


@njit(cache=True, inline="always")
def _screen_vertex(table, i, height, width, w_eps):
    """Pixel coordinates (x, y) of clip row i and their derivatives (dx/dX, dx/dW, dy/dY,
    dy/dW); a vertex with w <= w_eps is taken at w = 1 with no w derivative (as ``_screen``)."""
    w = np.float64(table[i, 3])
    if w > w_eps:
        inv = 1.0 / w
        x = (table[i, 0] * inv + 1.0) * 0.5 * width
        y = (1.0 - table[i, 1] * inv) * 0.5 * height
        return x, y, 0.5 * width * inv, -0.5 * width * table[i, 0] * inv * inv, \
            -0.5 * height * inv, 0.5 * height * table[i, 1] * inv * inv
    return (table[i, 0] + 1.0) * 0.5 * width, (1.0 - table[i, 1]) * 0.5 * height, 0.5 * width, 0.0, -0.5 * height, 0.0


@njit(parallel=True, cache=True)
def crossing_fwd(table, va, vb, hz, ortho, along, step, height, width, w_eps):
    """t (Q,) of ``antialias.crossing_fraction`` (clamped to [0, 1], 0.5 for an edge parallel
    to the pair's line) in table's dtype."""
    q_total = va.shape[0]
    t_out = np.empty(q_total, table.dtype)
    for q in prange(q_total):
        ax, ay, _, _, _, _ = _screen_vertex(table, va[q], height, width, w_eps)
        bx, by, _, _, _, _ = _screen_vertex(table, vb[q], height, width, w_eps)
        ua, ub, oa, ob = (ax, bx, ay, by) if hz[q] else (ay, by, ax, bx)
        denom = ob - oa
        if abs(denom) <= 1e-12:
            t_out[q] = 0.5
            continue
        u = ua + (ortho[q] - oa) * (ub - ua) / denom
        t_out[q] = min(max((u - along[q]) * step[q], 0.0), 1.0)
    return t_out


@njit(cache=True)
def crossing_bwd(out, table, va, vb, hz, ortho, along, step, g_t, height, width, w_eps):
    """Add the gradient of ``crossing_fwd`` w.r.t. table (M, 4) for the upstream gradient
    g_t (Q,) to ``out`` (M, 4) (serial: a few thousand crossings, and a parallel split's
    private buffers cost more than it saves)."""
    for q in range(va.shape[0]):
        if g_t[q] == 0.0:
            continue
        ax, ay, dax_x, dax_w, day_y, day_w = _screen_vertex(table, va[q], height, width, w_eps)
        bx, by, dbx_x, dbx_w, dby_y, dby_w = _screen_vertex(table, vb[q], height, width, w_eps)
        h = hz[q]
        ua, ub, oa, ob = (ax, bx, ay, by) if h else (ay, by, ax, bx)
        denom = ob - oa
        if abs(denom) <= 1e-12:
            continue
        lam = (ortho[q] - oa) / denom           # fraction along the edge a -> b
        t = (ua + lam * (ub - ua) - along[q]) * step[q]
        if t < 0.0 or t > 1.0:
            continue  # clamped: no gradient (torch's clamp passes it at the bounds too)
        gs = g_t[q] * step[q]
        g_ua = gs * (1.0 - lam)
        g_ub = gs * lam
        g_oa = gs * (ub - ua) * (lam - 1.0) / denom
        g_ob = -gs * (ub - ua) * lam / denom
        g_ax, g_ay, g_bx, g_by = (g_ua, g_oa, g_ub, g_ob) if h else (g_oa, g_ua, g_ob, g_ub)
        ia, ib = va[q], vb[q]
        out[ia, 0] += g_ax * dax_x
        out[ia, 1] += g_ay * day_y
        out[ia, 3] += g_ax * dax_w + g_ay * day_w
        out[ib, 0] += g_bx * dbx_x
        out[ib, 1] += g_by * dby_y
        out[ib, 3] += g_bx * dbx_w + g_by * dby_w


def crossing_arrays(va, vb, hz, ortho, along, step) -> tuple:
    """The EdgeCrossings fields :func:`crossing_fwd` / :func:`crossing_bwd` take, as numpy
    arrays (pixel-unit fields in float64)."""
    return (va.numpy(), vb.numpy(), hz.numpy(), ortho.to(torch.float64).numpy(),
            along.to(torch.float64).numpy(), step.to(torch.float64).numpy())


class CrossingFunction(torch.autograd.Function):
    """(table (M, 4) clip coordinates, EdgeCrossings fields) -> t (Q,) (``crossing_fraction``)."""

    @staticmethod
    def forward(ctx, table, va, vb, hz, ortho, along, step, height, width, w_eps):
        t = table.detach().contiguous()
        args = crossing_arrays(va, vb, hz, ortho, along, step)
        ctx.save_for_backward(t)
        ctx.args = args
        ctx.hw = (height, width, w_eps)
        return torch.from_numpy(crossing_fwd(t.numpy(), *args, height, width, w_eps))

    @staticmethod
    def backward(ctx, g_t):
        (t,) = ctx.saved_tensors
        h, w, eps = ctx.hw
        g = np.zeros((t.shape[0], 4), t.numpy().dtype)
        crossing_bwd(g, t.numpy(), *ctx.args, g_t.to(t.dtype).contiguous().numpy(), h, w, eps)
        return (torch.from_numpy(g),) + (None,) * 9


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


@njit(cache=True, inline="always")
def _pair_grads(g_out, near, far, t, delta, q, big_g, g_t):
    """Pair q's share of the blend's gradient: big_g[q] (C,), what the near pixel's input
    gains and the far one's loses, and g_t[q], the gradient of its crossing fraction."""
    tq = t[q]
    far_side = tq >= 0.5
    wf = tq - 0.5 if far_side else 0.0
    wn = 0.0 if far_side else 0.5 - tq
    s = 0.0
    for c in range(g_out.shape[1]):
        gf = g_out[far[q], c]
        gn = g_out[near[q], c]
        big_g[q, c] = gf * wf - gn * wn
        s += delta[q, c] * (gf if far_side else gn)
    g_t[q] = s


@njit(cache=True)
def _aa_grads(g_out, near, far, t, delta):
    """Per pair: G (Q, C), the gradient the near pixel's input gains (the far one's loses it),
    and g_t (Q,)."""
    q_total = near.shape[0]
    big_g = np.empty((q_total, g_out.shape[1]), g_out.dtype)
    g_t = np.empty(q_total, g_out.dtype)
    for q in range(q_total):
        _pair_grads(g_out, near, far, t, delta, q, big_g, g_t)
    return big_g, g_t


@njit(cache=True)
def _scatter_pair_grads(g_img, rows_near, rows_far, big_g):
    """g_img[rows_near] += G, g_img[rows_far] -= G (row -1 = none; only the first
    g_img.shape[1] channels)."""
    c_dim = g_img.shape[1]
    for q in range(rows_near.shape[0]):
        a = rows_near[q]
        b = rows_far[q]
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
            _scatter_pair_grads(g_color.numpy(), near.numpy(), far.numpy(), big_g)
        g_tt = torch.from_numpy(g_t).to(ctx.t_dtype) if ctx.needs_input_grad[1] else None
        return g_color, g_tt, None, None


@njit(cache=True, inline="always")
def _pre_blend(fg_col, row, bg, c, c_dim):
    """Composited value of channel c (alpha at c == c_dim) of the pixel whose foreground row
    is ``row`` (-1: background)."""
    if row >= 0:
        return fg_col[row, c] if c < c_dim else 1.0
    return bg[c] if c < c_dim else 0.0


@njit(parallel=True, cache=True)
def _composite_aa_fwd(fg_col, fg_pix, n_pix, bg, n_chunks, near, far, near_fg, far_fg, t, pa, width):
    """Dense (n_pix, C + 1): (bg, 0) on background, (colour, 1) on the foreground pixels, then
    the antialias blend of every pair: its target pixel (the far one when t >= 0.5, else the
    near one) moves toward the other by the box-filter weight. Returns the image and the
    pre-blend differences near - far (Q, C + 1).

    Each chunk of pixels writes its composite and then applies the pairs whose target it holds,
    in pair order, with pre-blend values read from the foreground list, so chunks never read
    each other's pixels and the sums are those of one serial pass. ``pa`` (Q,) =
    min(near, far) must be non-decreasing (the edge search's slot order), and both pixels of
    a pair lie within ``width`` of it."""
    c_dim = fg_col.shape[1]
    out = np.empty((n_pix, c_dim + 1), fg_col.dtype)
    delta = np.empty((near.shape[0], c_dim + 1), fg_col.dtype)
    step = (n_pix + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        lo = ch * step
        hi = min(n_pix, lo + step)
        # background everywhere, then the foreground rows over it: the fill is a loop LLVM
        # vectorises when the channel count is known (RGB, the common case)
        if c_dim == 3:
            b0, b1, b2 = bg[0], bg[1], bg[2]
            for i in range(lo, hi):
                out[i, 0] = b0
                out[i, 1] = b1
                out[i, 2] = b2
                out[i, 3] = 0.0
        else:
            for i in range(lo, hi):
                for c in range(c_dim):
                    out[i, c] = bg[c]
                out[i, c_dim] = 0.0
        for p in range(np.searchsorted(fg_pix, lo), np.searchsorted(fg_pix, hi)):
            i = fg_pix[p]
            for c in range(c_dim):
                out[i, c] = fg_col[p, c]
            out[i, c_dim] = 1.0
        for q in range(np.searchsorted(pa, lo - width), np.searchsorted(pa, hi)):
            tq = t[q]
            far_side = tq >= 0.5  # t = 0.5 (edge on the pixel boundary) belongs to the far side
            target = far[q] if far_side else near[q]
            if target < lo or target >= hi:
                continue
            for c in range(c_dim + 1):
                delta[q, c] = _pre_blend(fg_col, near_fg[q], bg, c, c_dim) - _pre_blend(fg_col, far_fg[q], bg, c, c_dim)
                d = delta[q, c]  # at the image's precision, as a serial pass over the image has it
                if far_side:
                    out[target, c] += d * (tq - 0.5)
                else:
                    out[target, c] -= d * (0.5 - tq)
    return out, delta


@njit(parallel=True, cache=True)
def _composite_aa_bwd(g_out, fg_pix, near, far, near_fg, far_fg, t, delta, pa, width, c_dim, n_chunks,
                      want_col):
    """Backward of :func:`_composite_aa_fwd` for g_out (n_pix, C + 1): g_fg (P, C) (the
    foreground rows of g_out plus each pair's share, empty unless ``want_col``) and g_t (Q,).
    Chunks of the foreground list apply the pairs touching their rows, in pair order."""
    q_total = near.shape[0]
    p_total = fg_pix.shape[0]
    big_g = np.empty((q_total, g_out.shape[1]), g_out.dtype)
    g_t = np.empty(q_total, g_out.dtype)
    q_step = (q_total + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        for q in range(ch * q_step, min(q_total, (ch + 1) * q_step)):
            _pair_grads(g_out, near, far, t, delta, q, big_g, g_t)
    g_fg = np.empty((p_total if want_col else 0, c_dim), g_out.dtype)
    if want_col:
        p_step = (p_total + n_chunks - 1) // n_chunks
        for ch in prange(n_chunks):
            lo = ch * p_step
            hi = min(p_total, lo + p_step)
            if lo >= hi:
                continue
            for p in range(lo, hi):
                for c in range(c_dim):
                    g_fg[p, c] = g_out[fg_pix[p], c]
            for q in range(np.searchsorted(pa, fg_pix[lo] - width), np.searchsorted(pa, fg_pix[hi - 1] + 1)):
                a = near_fg[q]
                b = far_fg[q]
                if a >= lo and a < hi:
                    for c in range(c_dim):
                        g_fg[a, c] += big_g[q, c]
                if b >= lo and b < hi:
                    for c in range(c_dim):
                        g_fg[b, c] -= big_g[q, c]
    return g_fg, g_t


def composite_aa(fg_col, fg_pix, n_pix, width, bg, pairs, t):
    """:func:`_composite_aa_fwd` with its chunking: numpy fg_col (P, C), fg_pix (P,), bg (C,),
    pairs = (near, far, near_fg, far_fg) (Q,) each, t (Q,). Returns the image (n_pix, C + 1),
    delta (Q, C + 1) and pa (Q,), the last two for :func:`composite_aa_grads`."""
    pa = np.minimum(pairs[0], pairs[1])
    out, delta = _composite_aa_fwd(fg_col, fg_pix, n_pix, bg, 4 * max(1, numba.get_num_threads()), *pairs, t, pa,
                                   width)
    return out, delta, pa


def composite_aa_grads(g_out, fg_pix, width, c_dim, pairs, t, delta, pa, want_col):
    """:func:`_composite_aa_bwd` for the outputs of :func:`composite_aa`: g_fg (P, C) and g_t (Q,)."""
    return _composite_aa_bwd(g_out, fg_pix, *pairs, t, delta, pa, width, c_dim, max(1, numba.get_num_threads()),
                             want_col)


class CompositeAAFunction(torch.autograd.Function):
    """Foreground colours (P, C) -> RGBA-like (n_pix, C + 1): colours with alpha 1 on the
    foreground over (bg, 0), then (when pairs are given) the antialias blend with crossing
    fractions t (Q,). One dense image is written and read; gradients go to the foreground
    colours and t. The pairs must be in the CPU edge search's order (see
    :func:`_composite_aa_fwd`)."""

    @staticmethod
    def forward(ctx, fg_col, t, fg_pix, n_pix, width, bg, near, far, near_fg, far_fg):
        col = fg_col.detach().contiguous()
        tt = t.detach().to(col.dtype).contiguous().numpy()
        pairs = (near.numpy(), far.numpy(), near_fg.numpy(), far_fg.numpy())
        out, delta, pa = composite_aa(col.numpy(), fg_pix.numpy(), n_pix, width, bg.to(col.dtype).numpy(), pairs, tt)
        ctx.save_for_backward(fg_pix)
        ctx.state = (pairs, tt, delta, pa)
        ctx.dtypes = (fg_col.dtype, t.dtype)
        ctx.c_dim = col.shape[1]
        ctx.width = width
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, g_out):
        (fg_pix,) = ctx.saved_tensors
        pairs, tt, delta, pa = ctx.state
        g = g_out.to(ctx.dtypes[0]).contiguous().numpy()
        want_col = ctx.needs_input_grad[0]
        g_fg, g_t = composite_aa_grads(g, fg_pix.numpy(), ctx.width, ctx.c_dim, pairs, tt, delta, pa, want_col)
        g_col = torch.from_numpy(g_fg).to(ctx.dtypes[0]) if want_col else None
        g_tt = torch.from_numpy(g_t).to(ctx.dtypes[1]) if ctx.needs_input_grad[1] else None
        return g_col, g_tt, None, None, None, None, None, None, None, None


class VertexColorRGBAFunction(torch.autograd.Function):
    """The whole RGBA render of a vertex-coloured mesh from a CPU raster, as one autograd node:
    (table (N * V, 4) clip coordinates, colors (V, C)) -> (n_pix, C + 1).

    The same values and gradients as rasterize's barycentrics, ``interpolate_fg``,
    ``crossing_fraction`` and :class:`CompositeAAFunction` chained (tests check it), without
    the intermediate gradient images: the barycentric and crossing gradients go into one
    buffer. ``rast``/``ec`` are the Raster and its EdgeCrossings (None: no antialiasing)."""

    @staticmethod
    def forward(ctx, table, colors, rast, ec, bg, w_eps):
        n, (h, w) = rast.num_views, rast.resolution
        t_np = table.detach().contiguous().numpy()
        col = colors.detach().contiguous()
        vidx = rast.corner_index(rast._faces).numpy()
        bary = rast._fg_bary.detach().numpy()
        fg = _interp_fg_fwd(col.numpy(), vidx, bary)
        if ec is not None:
            args = crossing_arrays(ec.va, ec.vb, ec.horizontal, ec.ortho, ec.along, ec.step)
            t = crossing_fwd(t_np, *args, h, w, w_eps).astype(fg.dtype, copy=False)
            pairs = (ec.near.numpy(), ec.far.numpy(), ec.near_fg.numpy(), ec.far_fg.numpy())
        else:
            args = None
            t = np.zeros(0, fg.dtype)
            pairs = (np.zeros(0, np.int64),) * 4
        fg_pix = rast._fg_pix.numpy()
        out, delta, pa = composite_aa(fg, fg_pix, n * h * w, w, bg.to(col.dtype).numpy(), pairs, t)
        ctx.save_for_backward(table, col)
        ctx.state = (rast, args, t, pairs, pa, delta, w_eps)
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx, g_out):
        table, col = ctx.saved_tensors
        rast, args, t, pairs, pa, delta, w_eps = ctx.state
        want_table, want_col = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        n, (h, w) = rast.num_views, rast.resolution
        num_v = rast.num_vertices
        fg_pix = rast._fg_pix.numpy()
        g = g_out.to(col.dtype).contiguous().numpy()
        g_fg, g_t = composite_aa_grads(g, fg_pix, w, col.shape[1], pairs, t, delta, pa, True)
        vidx = rast.corner_index(rast._faces).numpy()
        bary = rast._fg_bary.detach().numpy()
        g_col, g_bary = _interp_fg_bwd(g_fg, col.numpy(), vidx, bary, col.shape[0], _chunks(vidx.shape[0]),
                                       want_col, want_table)
        g_table = None
        if want_table:
            t_np = table.detach().contiguous().numpy()
            zndc = rast._fg_zndc.detach().numpy()
            g_tab = _bary_bwd(t_np, vidx, fg_pix, h, w, bary, zndc, g_bary.astype(t_np.dtype, copy=False), zndc,
                              False, *pixel_chunks(fg_pix, h * w, num_v), num_v)
            if args is not None:
                crossing_bwd(g_tab, t_np, *args, g_t.astype(t_np.dtype, copy=False), h, w, w_eps)
            g_table = torch.from_numpy(g_tab)
        return g_table, (torch.from_numpy(g_col) if want_col else None), None, None, None, None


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
        if wrap:  # the modulo (an integer division) only off the texture's edge
            xa = x0 if 0 <= x0 < wt else x0 % wt
            xb = x0 + 1 if 0 <= x0 + 1 < wt else (x0 + 1) % wt
            ya = y0 if 0 <= y0 < ht else y0 % ht
            yb = y0 + 1 if 0 <= y0 + 1 < ht else (y0 + 1) % ht
        else:
            xa, xb = min(max(x0, 0), wt - 1), min(max(x0 + 1, 0), wt - 1)
            ya, yb = min(max(y0, 0), ht - 1), min(max(y0 + 1, 0), ht - 1)
        for c in range(c_dim):
            top = tex[ya, xa, c] * (1 - fx) + tex[ya, xb, c] * fx
            bottom = tex[yb, xa, c] * (1 - fx) + tex[yb, xb, c] * fx
            out[p, c] = top * (1 - fy) + bottom * fy
    return out
