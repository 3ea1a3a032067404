"""Silhouette antialiasing in plain torch (the reference; ``cpu/antialias.py`` is the CPU fast
path), in the three steps of ``fancy123.render.antialias``: the edge search (vectorised over
all adjacent pixel pairs, not differentiable), the crossing fractions (differentiable w.r.t.
clip coordinates) and the blend. Device-agnostic: the ``torch`` renderer uses it on CUDA."""
from __future__ import annotations

import torch

from ..antialias import W_EPS, EdgeCrossings, cached_neighbours


def _facing(tri_clip: torch.Tensor) -> torch.Tensor:
    """Sign of the screen-space winding of triangles from clip coords (..., 3, 4), via the
    homogeneous 3x3 determinant of (x, y, w) rows (no division by w)."""
    x, y, w = tri_clip[..., 0], tri_clip[..., 1], tri_clip[..., 3]
    det = (x[..., 0] * (y[..., 1] * w[..., 2] - y[..., 2] * w[..., 1])
           - y[..., 0] * (x[..., 1] * w[..., 2] - x[..., 2] * w[..., 1])
           + w[..., 0] * (x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1]))
    return torch.sign(det)


def screen_coords(c: torch.Tensor, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Clip coords (..., 4) -> pixel coordinates (x, y) with row 0 at the top; w must be > 0."""
    ww = c[..., 3]
    ok = ww > W_EPS
    ww = torch.where(ok, ww, torch.ones_like(ww))
    return (c[..., 0] / ww + 1) * (0.5 * w), (1 - c[..., 1] / ww) * (0.5 * h)


def find_edge_crossings(rast, faces: torch.Tensor) -> EdgeCrossings:
    """The edge search of a :class:`~fancy123.render.raster.Raster` for ``faces`` (F, 3), on
    its device (``near_fg``/``far_fg`` are left None)."""
    n, (h, w) = rast.num_views, rast.resolution
    num_v = rast.num_vertices
    clip = rast.clip
    dev = rast.tri_id.device
    faces = faces.to(device=dev, dtype=torch.int64)
    tid = rast.tri_id
    # per (view, face) silhouette flags of the 3 edges
    nbr = cached_neighbours(faces).to(dev)
    face_clip = clip[:, faces]                                   # (N, F, 3, 4)
    facing = _facing(face_clip)                                  # (N, F)
    nb_facing = torch.gather(facing, 1, nbr.clamp_min(0).view(1, -1).expand(n, -1)).view(n, -1, 3)
    sil = (nbr[None] < 0) | (nb_facing != facing[..., None]) | (facing[..., None] == 0)  # (N, F, 3)
    sil_any = sil.any(-1)

    flat_id = tid.view(-1)
    idx = torch.arange(n * h * w, device=dev).view(n, h, w)
    pa = torch.cat([idx[:, :, :-1][tid[:, :, :-1] != tid[:, :, 1:]],
                    idx[:, :-1, :][tid[:, :-1, :] != tid[:, 1:, :]]])
    n_h = int((tid[:, :, :-1] != tid[:, :, 1:]).sum())
    horizontal = torch.zeros(pa.shape[0], dtype=torch.bool, device=dev)
    horizontal[:n_h] = True
    pb = torch.where(horizontal, pa + 1, pa + w)
    depth = rast.depth.view(-1)
    a_near = depth[pa] <= depth[pb]
    near = torch.where(a_near, pa, pb)
    far = torch.where(a_near, pb, pa)
    f = flat_id[near]
    view = near // (h * w)
    keep = sil_any[view, f]
    near, far, f, view, horizontal = near[keep], far[keep], f[keep], view[keep], horizontal[keep]

    corners = faces[f]                                           # (Q, 3)
    gidx = corners + (view * num_v)[:, None]
    cc = clip.reshape(n * num_v, 4)[gidx]                        # (Q, 3, 4)
    sx, sy = screen_coords(cc, h, w)
    w_ok = (cc[..., 3] > W_EPS).all(-1)
    col_n = (near % w).to(clip.dtype) + 0.5
    row_n = ((near // w) % h).to(clip.dtype) + 0.5
    col_f = (far % w).to(clip.dtype) + 0.5
    row_f = ((far // w) % h).to(clip.dtype) + 0.5
    su = torch.where(horizontal[:, None], sx, sy)
    so = torch.where(horizontal[:, None], sy, sx)
    ortho = torch.where(horizontal, row_n, col_n)
    along = torch.where(horizontal, col_n, row_n)
    step = torch.where(horizontal, col_f - col_n, row_f - row_n)

    best_t = torch.full_like(ortho, 2.0)
    best_k = torch.full(ortho.shape, -1, dtype=torch.int64, device=dev)
    sil_q = sil[view, f]                                         # (Q, 3)
    for k in range(3):
        k2 = (k + 1) % 3
        da = so[:, k] - ortho
        db = so[:, k2] - ortho
        crosses = (da >= 0) != (db >= 0)                         # half-open: a vertex counts once
        denom = torch.where(crosses, so[:, k2] - so[:, k], torch.ones_like(da))
        u = su[:, k] + (ortho - so[:, k]) * (su[:, k2] - su[:, k]) / denom
        t = (u - along) * step
        ok = crosses & (t >= 0) & (t <= 1) & sil_q[:, k] & w_ok & (t < best_t)
        best_t = torch.where(ok, t, best_t)
        best_k = torch.where(ok, torch.full_like(best_k, k), best_k)
    hit = best_k >= 0
    q = torch.nonzero(hit).squeeze(1)
    k = best_k[q]
    g = gidx[q]
    va = torch.gather(g, 1, k[:, None]).squeeze(1)
    vb = torch.gather(g, 1, ((k + 1) % 3)[:, None]).squeeze(1)
    return EdgeCrossings(near[q], far[q], va, vb, horizontal[q], ortho[q], along[q], step[q])


def crossing_fraction(ec: EdgeCrossings, clip: torch.Tensor, resolution: tuple[int, int]) -> torch.Tensor:
    """Where each pair's edge crosses the segment between the pixel centres, as a fraction in
    [0, 1] from the near centre (Q,), differentiable w.r.t. ``clip`` (N, V, 4)."""
    h, w = resolution
    table = clip.reshape(-1, 4)
    ax, ay = screen_coords(table[ec.va], h, w)
    bx, by = screen_coords(table[ec.vb], h, w)
    hz = ec.horizontal
    ua, ub = torch.where(hz, ax, ay), torch.where(hz, bx, by)
    oa, ob = torch.where(hz, ay, ax), torch.where(hz, by, bx)
    denom = ob - oa
    ok = denom.abs() > 1e-12
    denom = torch.where(ok, denom, torch.ones_like(denom))
    u = ua + (ec.ortho.to(clip.dtype) - oa) * (ub - ua) / denom
    t = (u - ec.along.to(clip.dtype)) * ec.step.to(clip.dtype)
    return torch.where(ok, t, torch.full_like(t, 0.5)).clamp(0, 1)


def blend_pairs(flat: torch.Tensor, t: torch.Tensor, near: torch.Tensor, far: torch.Tensor) -> torch.Tensor:
    """The antialias blend of a dense image flat (n_pix, C) for pairs near/far (Q,) int64 with
    crossing fractions t (Q,) -> (n_pix, C), differentiable w.r.t. flat and t."""
    t = t[:, None]
    c_near = flat[near]
    c_far = flat[far]
    delta = c_near - c_far
    # t = 0.5 (edge on the pixel boundary) belongs to the far side, so the gradient there is
    # the one-sided slope rather than relu's zero
    far_side = t >= 0.5
    w_far = torch.where(far_side, t - 0.5, torch.zeros_like(t))
    w_near = torch.where(far_side, torch.zeros_like(t), 0.5 - t)
    # one scatter-add (one copy of the image) for both sides of every pair
    out = flat.index_add(0, torch.cat([far, near]), torch.cat([delta * w_far, -delta * w_near]))
    return out
