"""``antialias``: analytic blending across silhouette edges (the idea of nvdiffrast's
antialias, Laine et al. 2020, section 3.4), which gives mask/RGB losses gradients that move
the outline.

For every pair of horizontally or vertically adjacent pixels with different triangle ids,
the nearer pixel's triangle is tested for a *silhouette* edge (a boundary edge, or one whose
neighbouring triangle faces the other way in this view) crossing the segment between the two
pixel centres. With the crossing at fraction ``t`` from the near pixel's centre, a 1D box
filter says the triangle covers ``t - 0.5`` of the far pixel (when ``t > 0.5``) or misses
``0.5 - t`` of the near one (when ``t < 0.5``); that pixel's colour moves toward the other
one by this amount. ``t`` is recomputed in torch from the clip coordinates of the edge, so
the blend is differentiable w.r.t. vertex positions as well as colours.

The edge search depends only on the geometry and is cached in the :class:`Raster`, so calling
``antialias`` repeatedly with new colours costs two gathers and two scatter-adds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .raster import Raster

_W_EPS = 1e-8


def face_neighbours(faces: torch.Tensor) -> torch.Tensor:
    """Across-edge neighbours (F, 3) int64: entry k is the face sharing edge
    (faces[:, k], faces[:, (k+1) % 3]), or -1 for a boundary or non-manifold edge."""
    f = faces.detach().to("cpu", torch.int64).numpy()
    n_faces = f.shape[0]
    if n_faces == 0:
        return torch.empty(0, 3, dtype=torch.int64, device=faces.device)
    a = f.reshape(-1)
    b = np.roll(f, -1, axis=1).reshape(-1)
    key = np.minimum(a, b) * (int(f.max()) + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.empty(ks.shape[0], bool)
    start[0] = True
    start[1:] = ks[1:] != ks[:-1]
    group = np.cumsum(start) - 1
    size = np.bincount(group)[group]
    first = np.nonzero(start & (size == 2))[0]
    e1, e2 = order[first], order[first + 1]
    nbr = np.full(3 * n_faces, -1, np.int64)
    nbr[e1] = e2 // 3
    nbr[e2] = e1 // 3
    return torch.from_numpy(nbr.reshape(n_faces, 3)).to(faces.device)


_TOPOLOGY_CACHE: dict = {}


def _cached_neighbours(faces: torch.Tensor) -> torch.Tensor:
    # Holding a reference to ``faces`` keeps its storage alive, so (data_ptr, version)
    # cannot be reused by another tensor while it is cached.
    key = (faces.data_ptr(), tuple(faces.shape), faces._version, faces.device)
    hit = _TOPOLOGY_CACHE.get("last")
    if hit is not None and hit[0] == key:
        return hit[2]
    nbr = face_neighbours(faces)
    _TOPOLOGY_CACHE["last"] = (key, faces, nbr)
    return nbr


@dataclass
class EdgeCrossings:
    """Pixel pairs whose colours are blended (cached edge search). All (Q,) tensors.

    near/far: flat pixel indices (into N*H*W) of the covered and the other pixel;
    va/vb: flat indices (into N*V) of the crossing silhouette edge's end points;
    horizontal: pair direction; ortho: pixel-unit coordinate of the pair's line across the
    direction; along: coordinate of the near centre along it; step: +1/-1 toward the far pixel;
    near_fg/far_fg: the pixels' rows in the raster's foreground list (-1 on background), where
    the search provides them (the CPU kernel does), else None.
    """

    near: torch.Tensor
    far: torch.Tensor
    va: torch.Tensor
    vb: torch.Tensor
    horizontal: torch.Tensor
    ortho: torch.Tensor
    along: torch.Tensor
    step: torch.Tensor
    near_fg: torch.Tensor | None = None
    far_fg: torch.Tensor | None = None


def _facing(tri_clip: torch.Tensor) -> torch.Tensor:
    """Sign of the screen-space winding of triangles from clip coords (..., 3, 4), via the
    homogeneous 3x3 determinant of (x, y, w) rows (no division by w)."""
    x, y, w = tri_clip[..., 0], tri_clip[..., 1], tri_clip[..., 3]
    det = (x[..., 0] * (y[..., 1] * w[..., 2] - y[..., 2] * w[..., 1])
           - y[..., 0] * (x[..., 1] * w[..., 2] - x[..., 2] * w[..., 1])
           + w[..., 0] * (x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1]))
    return torch.sign(det)


def _screen(c: torch.Tensor, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Clip coords (..., 4) -> pixel coordinates (x, y) with row 0 at the top; w must be > 0."""
    ww = c[..., 3]
    ok = ww > _W_EPS
    ww = torch.where(ok, ww, torch.ones_like(ww))
    return (c[..., 0] / ww + 1) * (0.5 * w), (1 - c[..., 1] / ww) * (0.5 * h)


def find_edge_crossings(rast: Raster, faces: torch.Tensor) -> EdgeCrossings:
    """Search the silhouette edges between adjacent pixels of ``rast`` (not differentiable):
    a numba kernel for CPU rasters, vectorised torch otherwise."""
    from . import raster as _raster
    if rast._fg_pix.device.type == "cpu" and _raster.FUSED:
        return _find_edge_crossings_cpu(rast, faces)
    return _find_edge_crossings_torch(rast, faces)


def _find_edge_crossings_cpu(rast: Raster, faces: torch.Tensor) -> EdgeCrossings:
    from ._fused import edge_search_fill, edge_search_mark, silhouette_masks
    nbr = _cached_neighbours(faces).cpu().numpy()
    clip = rast._clip.contiguous().numpy()
    f_np = faces.to(torch.int64).cpu().numpy()
    sil = silhouette_masks(clip, f_np, nbr)
    tri_id = rast.ids_for_kernels
    entries, count = edge_search_mark(tri_id, rast._depth.numpy(), clip, f_np, sil, _W_EPS)
    out = [torch.from_numpy(a) for a in edge_search_fill(entries, count, tri_id, rast._fg_pix.numpy(), f_np,
                                                         rast.num_vertices)]
    dtype = rast._clip.dtype
    return EdgeCrossings(*out[:5], *(a.to(dtype) for a in out[5:8]), *out[8:])


def _find_edge_crossings_torch(rast: Raster, faces: torch.Tensor) -> EdgeCrossings:
    n, (h, w) = rast.num_views, rast.resolution
    num_v = rast.num_vertices
    clip = rast._clip
    dev = rast.tri_id.device
    faces = faces.to(device=dev, dtype=torch.int64)
    tid = rast.tri_id
    # per (view, face) silhouette flags of the 3 edges
    nbr = _cached_neighbours(faces).to(dev)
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
    depth = rast._depth.view(-1)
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
    sx, sy = _screen(cc, h, w)
    w_ok = (cc[..., 3] > _W_EPS).all(-1)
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
    from . import raster as _raster
    if clip.device.type == "cpu" and _raster.FUSED:
        from ._fused import CrossingFunction
        return CrossingFunction.apply(table, ec.va, ec.vb, ec.horizontal, ec.ortho, ec.along, ec.step, h, w, _W_EPS)
    ax, ay = _screen(table[ec.va], h, w)
    bx, by = _screen(table[ec.vb], h, w)
    hz = ec.horizontal
    ua, ub = torch.where(hz, ax, ay), torch.where(hz, bx, by)
    oa, ob = torch.where(hz, ay, ax), torch.where(hz, by, bx)
    denom = ob - oa
    ok = denom.abs() > 1e-12
    denom = torch.where(ok, denom, torch.ones_like(denom))
    u = ua + (ec.ortho.to(clip.dtype) - oa) * (ub - ua) / denom
    t = (u - ec.along.to(clip.dtype)) * ec.step.to(clip.dtype)
    return torch.where(ok, t, torch.full_like(t, 0.5)).clamp(0, 1)


def antialias(color: torch.Tensor, rast: Raster, clip: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Blend colours across silhouette edges.

    Args:
        color: (N, H, W, C) image rendered with ``rast`` (background already composited).
        rast: the raster of ``clip``/``faces``.
        clip: (N, V, 4) the clip coordinates that were rasterised (gradients flow into them).
        faces: (F, 3).
    Returns:
        (N, H, W, C) antialiased image, differentiable w.r.t. ``color`` and ``clip``.
        Edges of triangles with a vertex behind the camera are not blended.
    """
    n, (h, w) = rast.num_views, rast.resolution
    if color.ndim != 4 or color.shape[:3] != (n, h, w):
        raise ValueError(f"color must be (N, H, W, C) = ({n}, {h}, {w}, C), got {tuple(color.shape)}")
    if clip.shape[:2] != (n, rast.num_vertices):
        raise ValueError(f"clip {tuple(clip.shape)} does not match the raster ({n} views, "
                         f"{rast.num_vertices} vertices)")
    ec = edge_crossings(rast, faces)
    from . import raster as _raster
    flat = color.reshape(n * h * w, color.shape[-1])
    t = crossing_fraction(ec, clip, (h, w)).to(color.dtype)
    if color.device.type == "cpu" and _raster.FUSED:
        from ._fused import AntialiasFunction
        return AntialiasFunction.apply(flat, t, ec.near, ec.far).view_as(color)
    t = t[:, None]
    c_near = flat[ec.near]
    c_far = flat[ec.far]
    delta = c_near - c_far
    # t = 0.5 (edge on the pixel boundary) belongs to the far side, so the gradient there is
    # the one-sided slope rather than relu's zero
    far_side = t >= 0.5
    w_far = torch.where(far_side, t - 0.5, torch.zeros_like(t))
    w_near = torch.where(far_side, torch.zeros_like(t), 0.5 - t)
    # one scatter-add (one copy of the image) for both sides of every pair
    out = flat.index_add(0, torch.cat([ec.far, ec.near]), torch.cat([delta * w_far, -delta * w_near]))
    return out.view_as(color)


def edge_crossings(rast: Raster, faces: torch.Tensor) -> EdgeCrossings:
    """The (cached) edge search of ``rast`` for ``faces``, as ``antialias`` uses it."""
    c = rast.aa_cache
    if c is None or c[0] is not faces or c[1] != faces._version:
        rast.aa_cache = c = (faces, faces._version, find_edge_crossings(rast, faces))
    return c[2]
