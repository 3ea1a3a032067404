"""``render_rgba`` on CPU tensors in one pass (numba): shading at the foreground pixels only,
then compositing over the background and the antialias blend in one pass over the image (and
one back), instead of dense interpolate + composite + antialias images.

For vertex colours the whole render (barycentrics, interpolation, crossing fractions,
composite, blend) is one autograd node, :class:`VertexColorRGBAFunction`. Images and
gradients equal the composition of the four ops (``shading.composite_rgba``; tests check it).
"""
from __future__ import annotations

from typing import Sequence

import numba
import numpy as np
import torch
from numba import njit, prange

from ..antialias import W_EPS
from ..ops import corner_rows
from ..reference.texture import texture
from ..shading import UNTEXTURED_GREY
from .antialias import crossing_arrays, crossing_bwd, crossing_fraction, crossing_fwd, pair_grads
from .barycentrics import bary_bwd, pixel_chunks
from .interpolate import interp_fg_bwd, interp_fg_fwd, interpolate_fg, scatter_chunks
from .texture import texture_bilinear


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
            pair_grads(g_out, near, far, t, delta, q, big_g, g_t)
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
        vidx = rast.corner_index(rast.faces).numpy()
        bary = rast.fg_bary.detach().numpy()
        fg = interp_fg_fwd(col.numpy(), vidx, bary)
        if ec is not None:
            args = crossing_arrays(ec.va, ec.vb, ec.horizontal, ec.ortho, ec.along, ec.step)
            t = crossing_fwd(t_np, *args, h, w, w_eps).astype(fg.dtype, copy=False)
            pairs = (ec.near.numpy(), ec.far.numpy(), ec.near_fg.numpy(), ec.far_fg.numpy())
        else:
            args = None
            t = np.zeros(0, fg.dtype)
            pairs = (np.zeros(0, np.int64),) * 4
        fg_pix = rast.fg_pix.numpy()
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
        fg_pix = rast.fg_pix.numpy()
        g = g_out.to(col.dtype).contiguous().numpy()
        g_fg, g_t = composite_aa_grads(g, fg_pix, w, col.shape[1], pairs, t, delta, pa, True)
        vidx = rast.corner_index(rast.faces).numpy()
        bary = rast.fg_bary.detach().numpy()
        g_col, g_bary = interp_fg_bwd(g_fg, col.numpy(), vidx, bary, col.shape[0], scatter_chunks(vidx.shape[0]),
                                       want_col, want_table)
        g_table = None
        if want_table:
            t_np = table.detach().contiguous().numpy()
            zndc = rast.fg_zndc.detach().numpy()
            g_tab = bary_bwd(t_np, vidx, fg_pix, h, w, bary, zndc, g_bary.astype(t_np.dtype, copy=False), zndc,
                              False, *pixel_chunks(fg_pix, h * w, num_v), num_v)
            if args is not None:
                crossing_bwd(g_tab, t_np, *args, g_t.astype(t_np.dtype, copy=False), h, w, w_eps)
            g_table = torch.from_numpy(g_tab)
        return g_table, (torch.from_numpy(g_col) if want_col else None), None, None, None, None



def _shade_fg(mesh, rast, dtype) -> torch.Tensor:
    """Surface colour at the foreground pixels only (P, 3), as ``shading.shade_colors``:
    vertex colours, else the UV texture, else flat grey."""
    if mesh.vertex_colors is not None:
        return interpolate_fg(*corner_rows(mesh.vertex_colors.to(dtype), rast, mesh.faces), rast.fg_bary)
    if mesh.uv is not None and mesh.texture is not None:
        uv = interpolate_fg(*corner_rows(mesh.uv, rast, mesh.faces), rast.fg_bary)
        if torch.is_grad_enabled() and (uv.requires_grad or mesh.texture.requires_grad):
            return texture(mesh.texture, uv).to(dtype)
        tex = mesh.texture.detach().contiguous()
        return torch.from_numpy(texture_bilinear(tex.numpy(), uv.detach().to(tex.dtype).contiguous().numpy(),
                                                 True)).to(dtype)
    return torch.full((rast.fg_pix.shape[0], 3), UNTEXTURED_GREY, dtype=dtype)


def shade_rgba(mesh, rast, clip: torch.Tensor, background: Sequence[float], antialias: bool,
               edge_crossings) -> torch.Tensor:
    """``render_rgba`` of a CPU raster: (N, H, W, 4), differentiable w.r.t. clip (N, V, 4),
    the vertex colours and the texture. ``edge_crossings(rast, faces)`` gives the (cached) CPU
    edge search (its pairs must carry ``near_fg``/``far_fg``)."""
    dtype = clip.dtype
    n, (h, w) = rast.num_views, rast.resolution
    bg = torch.as_tensor(background, dtype=dtype)
    if mesh.vertex_colors is not None:
        # one autograd node for the whole render (the common case of the enhancers' losses)
        ec = edge_crossings(rast, mesh.faces) if antialias else None
        table = clip.reshape(n * rast.num_vertices, 4)
        out = VertexColorRGBAFunction.apply(table, mesh.vertex_colors.to(dtype), rast, ec, bg, W_EPS)
        return out.view(n, h, w, 4)
    fg = _shade_fg(mesh, rast, dtype)
    if antialias:
        ec = edge_crossings(rast, mesh.faces)
        t = crossing_fraction(ec, clip, (h, w)).to(dtype)
        near, far, near_fg, far_fg = ec.near, ec.far, ec.near_fg, ec.far_fg  # the CPU search fills the rows
    else:
        t = torch.zeros(0, dtype=dtype)
        near = far = near_fg = far_fg = torch.zeros(0, dtype=torch.int64)
    out = CompositeAAFunction.apply(fg, t, rast.fg_pix, n * h * w, w, bg, near, far, near_fg, far_fg)
    return out.view(n, h, w, 4)
