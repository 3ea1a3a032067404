"""Silhouette antialiasing on the CPU (numba), in the three steps of ``antialias``:

1. the edge search (:func:`find_edge_crossings`): silhouette flags per (view, face), then one
   pass over the id image marking the pixel pairs a silhouette edge crosses, and one filling
   the :class:`~fancy123.render.antialias.EdgeCrossings` in slot order (with the pixels' rows
   in the foreground list, which ``composite.py`` uses);
2. the crossing fractions (:class:`CrossingFunction`), differentiable w.r.t. clip coordinates;
3. the blend of each pair's colours (:class:`AntialiasFunction`).

Values and gradients equal ``reference/antialias.py`` (tests check them).
"""
from __future__ import annotations

import numpy as np
import torch
from numba import njit, prange

from ..antialias import W_EPS, EdgeCrossings, cached_neighbours


# ----------------------------------------------------------------------------- edge search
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



def find_edge_crossings(rast, faces: torch.Tensor) -> EdgeCrossings:
    """The edge search of a CPU :class:`~fancy123.render.raster.Raster` for ``faces`` (F, 3)
    (not differentiable); fills ``near_fg``/``far_fg``."""
    nbr = cached_neighbours(faces).cpu().numpy()
    clip = rast.clip.contiguous().numpy()
    f_np = faces.to(torch.int64).cpu().numpy()
    sil = silhouette_masks(clip, f_np, nbr)
    tri_id = rast.ids_for_kernels
    entries, count = edge_search_mark(tri_id, rast.depth.numpy(), clip, f_np, sil, W_EPS)
    out = [torch.from_numpy(a) for a in edge_search_fill(entries, count, tri_id, rast.fg_pix.numpy(), f_np,
                                                         rast.num_vertices)]
    dtype = rast.clip.dtype
    return EdgeCrossings(*out[:5], *(a.to(dtype) for a in out[5:8]), *out[8:])


# ----------------------------------------------------------------------------- crossing fractions
@njit(cache=True, inline="always")
def _screen_vertex(table, i, height, width, w_eps):
    """Pixel coordinates (x, y) of clip row i and their derivatives (dx/dX, dx/dW, dy/dY,
    dy/dW); a vertex with w <= w_eps is taken at w = 1 with no w derivative (as ``reference.antialias.screen_coords``)."""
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
    """t (Q,) of ``reference.antialias.crossing_fraction`` (clamped to [0, 1], 0.5 for an edge parallel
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



def crossing_fraction(ec: EdgeCrossings, clip: torch.Tensor, resolution: tuple[int, int]) -> torch.Tensor:
    """t (Q,) of each pair (``antialias.crossing_fraction``), differentiable w.r.t. ``clip``
    (N, V, 4) (CPU)."""
    h, w = resolution
    return CrossingFunction.apply(clip.reshape(-1, 4), ec.va, ec.vb, ec.horizontal, ec.ortho, ec.along, ec.step,
                                  h, w, W_EPS)


# ----------------------------------------------------------------------------- blend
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
def pair_grads(g_out, near, far, t, delta, q, big_g, g_t):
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
        pair_grads(g_out, near, far, t, delta, q, big_g, g_t)
    return big_g, g_t


@njit(cache=True)
def _scatterpair_grads(g_img, rows_near, rows_far, big_g):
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
            _scatterpair_grads(g_color.numpy(), near.numpy(), far.numpy(), big_g)
        g_tt = torch.from_numpy(g_t).to(ctx.t_dtype) if ctx.needs_input_grad[1] else None
        return g_color, g_tt, None, None



def blend_pairs(flat: torch.Tensor, t: torch.Tensor, near: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """The antialias blend of a dense image flat (n_pix, C) for pairs near/far (Q,) with
    crossing fractions t (Q,) -> (n_pix, C), differentiable w.r.t. flat and t."""
    return AntialiasFunction.apply(flat, t, near, far)
