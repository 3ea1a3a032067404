"""CPU rasterisation (numba): the triangle-id search (the renderer's hot spot) and the
foreground compaction.

The id search runs here for every ``torch`` renderer raster, CUDA inputs included (their clip
coordinates are copied over and the ids copied back): it is not differentiable, and the
barycentrics are recomputed from the clip coordinates of the hit triangle (on CPU tensors
with the kernels by ``compact_bary``, their gradient in ``barycentrics.py``; otherwise in
``reference/raster.py``).

The id search has two passes, each one parallel region (few launches: on a loaded machine
every wake-up of the worker threads costs):

1. ``project_vertices``: screen position and NDC depth of every (view, vertex), once: a vertex
   is shared by about six faces, so this is six times fewer divisions than per-face setup.
2. ``raster_parts``: one task per view z-buffers its faces in face order (with fewer views
   than threads keep busy, each view's faces are dealt in blocks to several *parts* with their
   own buffers, which ``merge_parts`` combines: nearest fragment, equal depths to the lower id). Setup and pixel
   tests happen in registers, face after face: no triangle list is stored or binned (at
   InstantMesh densities the mean triangle covers one or two pixels, so per-triangle work,
   not pixel tests, is what costs). Faces turned away from the camera are drawn in a second
   pass, where a look at the depths already in their bounding box rejects most without an
   edge test; a tie rule keeps the image exactly that of one pass in face order. Faces
   crossing the near plane are clipped on the spot (Sutherland-Hodgman in clip space, at
   most two triangles). The foreground count of every band of rows, which ``compact_bary``
   needs, is counted while the view is in cache.

Edge functions are evaluated in float64 from vertex positions rounded to float32, identically
for both triangles of a shared edge (no cracks or double hits), with the top-left fill rule,
pixel centres at +0.5 and row 0 at the top.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from .barycentrics import bary_at

BLOCK_FACES = 256   # faces per round-robin block of a part (keeps shared vertices in cache)
SPAN_MIN_WIDTH = 4  # bounding boxes at least this many columns wider than one get per-row spans


@njit(parallel=True, cache=True)
def project_vertices(clip, height, width):
    """Screen coordinates of clip-space vertices.

    Args:
        clip: (N, V, 4) float32 clip coordinates.
    Returns:
        scr (N, V, 3) float64: x, y in pixels (row 0 = top; rounded to float32 so that every
        face sees the same value) and NDC depth z / w; front (N, V) bool: z >= -w (in front
        of the near plane).
    """
    n_views, n_verts = clip.shape[0], clip.shape[1]
    scr = np.empty((n_views, n_verts, 3), np.float64)
    front = np.empty((n_views, n_verts), np.bool_)
    hw = 0.5 * width
    hh = 0.5 * height
    for v in prange(n_verts):  # views inside: no integer division per vertex
        for n in range(n_views):
            w = np.float64(clip[n, v, 3])
            z = np.float64(clip[n, v, 2])
            front[n, v] = z + w >= 0.0
            scr[n, v, 0] = np.float64(np.float32((clip[n, v, 0] / w + 1.0) * hw))
            scr[n, v, 1] = np.float64(np.float32((1.0 - clip[n, v, 1] / w) * hh))
            scr[n, v, 2] = z / w
    return scr, front


@njit(cache=True, inline="always")
def _pixel_box(xa, ya, xb, yb, xc, yc, height, width):
    """(r0, r1, c0, c1): the rows and columns of the pixel centres in the triangle's bounding
    box, clamped to the image (r0 > r1 or c0 > c1: none)."""
    r0 = max(int(math.ceil(min(ya, min(yb, yc)) - 0.5)), 0)
    r1 = min(int(math.floor(max(ya, max(yb, yc)) - 0.5)), height - 1)
    c0 = max(int(math.ceil(min(xa, min(xb, xc)) - 0.5)), 0)
    c1 = min(int(math.floor(max(xa, max(xb, xc)) - 0.5)), width - 1)
    return r0, r1, c0, c1


@njit(cache=True, inline="always")
def _screen_area(xa, ya, xb, yb, xc, yc):
    """Twice the signed screen area (y down): positive for faces clockwise in NDC."""
    return (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)


@njit(cache=True, inline="always")
def _raster_tri(zb, ib, fid, xa, ya, za, xb, yb, zb_, xc, yc, zc, height, width, after_higher_ids):
    """Z-test one screen triangle (pixel coordinates, NDC depths) into one view's buffers.

    Faces drawn in increasing id order keep the earlier one on an exact depth tie; a face
    drawn ``after_higher_ids`` wins a tie against a higher id, so the result is the same."""
    r0, r1, c0, c1 = _pixel_box(xa, ya, xb, yb, xc, yc, height, width)
    if r0 > r1 or c0 > c1:
        return  # covers no pixel centre
    _fill_tri(zb, ib, fid, r0, r1, c0, c1, _screen_area(xa, ya, xb, yb, xc, yc),
              xa, ya, za, xb, yb, zb_, xc, yc, zc, after_higher_ids)


@njit(cache=True, inline="always")
def _fill_tri(zb, ib, fid, r0, r1, c0, c1, area, xa, ya, za, xb, yb, zb_, xc, yc, zc, after_higher_ids):
    """:func:`_raster_tri` for a triangle whose non-empty pixel box (``_pixel_box``) and
    screen area (``_screen_area``) the caller has already computed."""
    if area == 0.0 or not math.isfinite(area):
        return
    if area < 0.0:  # make it clockwise on screen (y down); no culling
        xb, yb, zb_, xc, yc, zc = xc, yc, zc, xb, yb, zb_
        area = -area
    inv = 1.0 / area
    dzx = ((zb_ - za) * (yc - ya) - (zc - za) * (yb - ya)) * inv
    dzy = ((zc - za) * (xb - xa) - (zb_ - za) * (xc - xa)) * inv
    # top-left rule for a clockwise triangle in y-down coordinates: an edge a->b is "top"
    # when horizontal and running rightwards, "left" when running upwards
    tl0 = (yb == yc and xc > xb) or yc < yb  # edge b->c (opposite a)
    tl1 = (yc == ya and xa > xc) or ya < yc  # edge c->a
    tl2 = (ya == yb and xb > xa) or yb < ya  # edge a->b
    x0, y0, x1, y1, x2, y2 = xa, ya, xb, yb, xc, yc
    # w > 0 is w - 5e-324 >= 0 (the smallest subnormal, exactly), so one min() of the three
    # biased edge functions tests inside-or-on-a-kept-edge without a branch per edge
    b0 = 0.0 if tl0 else 5e-324
    b1 = 0.0 if tl1 else 5e-324
    b2 = 0.0 if tl2 else 5e-324
    e0x, e0y = x2 - x1, y2 - y1
    e1x, e1y = x0 - x2, y0 - y2
    e2x, e2y = x1 - x0, y1 - y0
    wide = c1 - c0 >= SPAN_MIN_WIDTH
    q0 = q1 = q2 = 0.0
    if wide:
        q0 = 1.0 / e0y if e0y != 0.0 else 0.0
        q1 = 1.0 / e1y if e1y != 0.0 else 0.0
        q2 = 1.0 / e2y if e2y != 0.0 else 0.0
    for r in range(r0, r1 + 1):
        py = r + 0.5
        lo, hi = c0, c1
        if wide:
            # per-row span between the edges: edge i is w_i = ex_i * (py - y_j) - ey_i * (px - x_j)
            # >= 0, i.e. px <= or >= x_j + ex_i * (py - y_j) / ey_i; estimated in float and
            # widened far beyond its rounding error, the exact test below decides
            flo = np.float64(c0)
            fhi = np.float64(c1)
            for e in range(3):
                if e == 0:
                    ex, ey, q, xj, yj = e0x, e0y, q0, x1, y1
                elif e == 1:
                    ex, ey, q, xj, yj = e1x, e1y, q1, x2, y2
                else:
                    ex, ey, q, xj, yj = e2x, e2y, q2, x0, y0
                d = ex * (py - yj) * q
                v = xj + d - 0.5  # column whose centre is on the edge
                m = 1e-4 + 1e-9 * (abs(xj) + abs(d))
                if ey > 0.0:
                    fhi = min(fhi, v + m)
                elif ey < 0.0:
                    flo = max(flo, v - m)
            if not (flo <= fhi):
                continue
            lo = max(c0, int(math.ceil(flo)))
            hi = min(c1, int(math.floor(fhi)))
        a0 = e0x * (py - y1)
        a1 = e1x * (py - y2)
        a2 = e2x * (py - y0)
        zy = za + (py - y0) * dzy
        for c in range(lo, hi + 1):
            px = c + 0.5
            w0 = a0 - e0y * (px - x1)
            w1 = a1 - e1y * (px - x2)
            w2 = a2 - e2y * (px - x0)
            if min(w0 - b0, min(w1 - b1, w2 - b2)) >= 0.0:
                z = zy + (px - x0) * dzx
                # compare at the stored precision: an exact depth tie (coplanar duplicate
                # faces) keeps the earlier face, as the merge of parts does
                z32 = np.float32(z)
                zold = zb[r, c]
                if (z32 < zold or (after_higher_ids and z32 == zold and fid < ib[r, c])) and z <= 1.0:
                    zb[r, c] = z32
                    ib[r, c] = fid


OCCLUSION_MAX_PIXELS = 16  # deferred faces with bounding boxes up to this many pixels get the depth reject


@njit(cache=True, inline="always")
def _occluded(zb, r0, r1, c0, c1, z_near):
    """True when a triangle with pixel box (r0, r1, c0, c1) (non-empty) and nearest vertex
    depth ``z_near`` can win no pixel: it is farther than everything already drawn in the box
    (NDC depth is affine on screen, so no point of the triangle is nearer than its nearest
    vertex). The margin covers rounding to float32, so a tie is never rejected. Boxes of more
    than ``OCCLUSION_MAX_PIXELS`` are not tested."""
    if (r1 - r0 + 1) * (c1 - c0 + 1) > OCCLUSION_MAX_PIXELS:
        return False
    z_far = -np.inf
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            z_far = max(z_far, np.float64(zb[r, c]))
    return z_near > z_far + 1e-6 * (1.0 + abs(z_far))


@njit(cache=True)  # a real call: rare, and inlining it would bloat the hot loop
def _raster_clipped(zb, ib, fid, clip, n, i0, i1, i2, poly, height, width):
    """Clip a face crossing the near plane (z >= -w) in clip space and rasterise the (one or
    two) triangles of the fan."""
    hw = 0.5 * width
    hh = 0.5 * height
    m = 0
    for k in range(3):
        a = i0 if k == 0 else (i1 if k == 1 else i2)
        b = i1 if k == 0 else (i2 if k == 1 else i0)
        da = np.float64(clip[n, a, 2]) + clip[n, a, 3]
        db = np.float64(clip[n, b, 2]) + clip[n, b, 3]
        if da >= 0.0:
            for c in range(4):
                poly[m, c] = clip[n, a, c]
            m += 1
        if (da >= 0.0) != (db >= 0.0):
            s = da / (da - db)
            for c in range(4):
                poly[m, c] = clip[n, a, c] + s * (np.float64(clip[n, b, c]) - clip[n, a, c])
            m += 1
    for j in range(m):
        w = poly[j, 3]
        x = np.float64(np.float32((poly[j, 0] / w + 1.0) * hw))
        y = np.float64(np.float32((1.0 - poly[j, 1] / w) * hh))
        poly[j, 2] = poly[j, 2] / w
        poly[j, 0] = x
        poly[j, 1] = y
    for j in range(1, m - 1):
        _raster_tri(zb, ib, fid, poly[0, 0], poly[0, 1], poly[0, 2], poly[j, 0], poly[j, 1], poly[j, 2],
                    poly[j + 1, 0], poly[j + 1, 1], poly[j + 1, 2], height, width, False)


@njit(parallel=True, cache=True)
def raster_parts(clip, scr, front, faces, height, width, n_parts, block, band_rows):
    """Z-buffer every part of the faces of every view into its own buffers.

    Args:
        clip: (N, V, 4) float32; scr, front: :func:`project_vertices`; faces: (F, 3) int32;
        n_parts: parts per view; block: faces per round-robin block.
    Returns:
        depth (n_parts, N, H, W) float32 NDC z / w (+inf where the part covers nothing;
        fragments with z / w > 1 are dropped), tri_id (n_parts, N, H, W) int32 (-1 there),
        and with one part the foreground count of every (view, band of ``band_rows`` rows)
        (N*B,) (counted while the view is still in cache; ``merge_parts`` does it otherwise).
    """
    n_views = clip.shape[0]
    n_faces = faces.shape[0]
    n_blocks = (n_faces + block - 1) // block
    depth = np.empty((n_parts, n_views, height, width), np.float32)
    tri_id = np.empty((n_parts, n_views, height, width), np.int32)
    n_bands = (height + band_rows - 1) // band_rows
    fg_count = np.zeros(n_views * n_bands if n_parts == 1 else 0, np.int64)
    for task in prange(n_parts * n_views):
        n = task // n_parts
        part = task - n * n_parts
        zb = depth[part, n]
        ib = tri_id[part, n]
        zb[:] = np.inf
        ib[:] = -1
        poly = np.empty((4, 4), np.float64)
        # deferred faces: id, pixel box and nearest depth, recorded while the coordinates are
        # in registers (the second pass then reads this list in order instead of 3 vertex rows)
        max_deferred = n_faces // n_parts + block
        d_face = np.empty(max_deferred, np.int32)
        d_box = np.empty((max_deferred, 4), np.int32)
        d_near = np.empty(max_deferred, np.float64)
        n_deferred = 0
        for blk in range(part, n_blocks, n_parts):
            for f in range(blk * block, min(n_faces, (blk + 1) * block)):
                i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
                k_front = np.int32(front[n, i0]) + np.int32(front[n, i1]) + np.int32(front[n, i2])
                if k_front == 3:
                    xa, ya, xb, yb, xc, yc = scr[n, i0, 0], scr[n, i0, 1], scr[n, i1, 0], scr[n, i1, 1], \
                        scr[n, i2, 0], scr[n, i2, 1]
                    r0, r1, c0, c1 = _pixel_box(xa, ya, xb, yb, xc, yc, height, width)
                    if r0 > r1 or c0 > c1:
                        continue  # covers no pixel centre
                    area = _screen_area(xa, ya, xb, yb, xc, yc)
                    if area > 0.0:
                        # clockwise in NDC: facing away under the usual counter-clockwise
                        # winding, so usually hidden; drawn after the others (see below)
                        d_face[n_deferred] = f
                        d_box[n_deferred, 0] = r0
                        d_box[n_deferred, 1] = r1
                        d_box[n_deferred, 2] = c0
                        d_box[n_deferred, 3] = c1
                        d_near[n_deferred] = min(scr[n, i0, 2], min(scr[n, i1, 2], scr[n, i2, 2]))
                        n_deferred += 1
                        continue
                    _fill_tri(zb, ib, f, r0, r1, c0, c1, area, xa, ya, scr[n, i0, 2], xb, yb, scr[n, i1, 2],
                              xc, yc, scr[n, i2, 2], False)
                elif k_front > 0:
                    _raster_clipped(zb, ib, f, clip, n, i0, i1, i2, poly, height, width)
        # Second pass, in face order: once the front-facing faces are in the z-buffer, most of
        # these are behind them, which a look at the depths in their (small) bounding box
        # shows without any edge test. Those drawn win depth ties against higher ids only,
        # so the image is exactly that of one pass in face order, whatever the winding.
        for j in range(n_deferred):
            if _occluded(zb, d_box[j, 0], d_box[j, 1], d_box[j, 2], d_box[j, 3], d_near[j]):
                continue
            f = d_face[j]
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            xa, ya, xb, yb, xc, yc = scr[n, i0, 0], scr[n, i0, 1], scr[n, i1, 0], scr[n, i1, 1], \
                scr[n, i2, 0], scr[n, i2, 1]
            _fill_tri(zb, ib, f, d_box[j, 0], d_box[j, 1], d_box[j, 2], d_box[j, 3], _screen_area(xa, ya, xb, yb, xc, yc),
                      xa, ya, scr[n, i0, 2], xb, yb, scr[n, i1, 2], xc, yc, scr[n, i2, 2], True)
        if n_parts == 1:
            for r in range(height):
                k = 0
                for c in range(width):
                    if ib[r, c] >= 0:
                        k += 1
                fg_count[n * n_bands + r // band_rows] += k
    return depth, tri_id, fg_count


@njit(parallel=True, cache=True)
def merge_parts(depth_parts, id_parts, band_rows):
    """Nearest fragment over the parts (equal depth: lower face id). Returns tri_id (N, H, W)
    int32, depth (N, H, W) float32 and the foreground count of every (view, band) (N*B,)."""
    n_parts, n_views, height, width = depth_parts.shape
    n_bands = (height + band_rows - 1) // band_rows
    fg_count = np.zeros(n_views * n_bands, np.int64)
    tri_id = np.empty((n_views, height, width), np.int32)
    depth = np.empty((n_views, height, width), np.float32)
    for task in prange(n_views * n_bands):
        n = task // n_bands
        b = task - n * n_bands
        k = 0
        for r in range(b * band_rows, min(height, (b + 1) * band_rows)):
            for c in range(width):
                z = depth_parts[0, n, r, c]
                f = id_parts[0, n, r, c]
                for p in range(1, n_parts):
                    zp = depth_parts[p, n, r, c]
                    fp = id_parts[p, n, r, c]
                    if zp < z or (zp == z and fp >= 0 and (f < 0 or fp < f)):
                        z = zp
                        f = fp
                depth[n, r, c] = z
                tri_id[n, r, c] = f
                if f >= 0:
                    k += 1
        fg_count[task] = k
    return tri_id, depth, fg_count



@njit(parallel=True, cache=True)
def compact_bary(tri_id, fg_count, faces, num_v, table, band_rows, order, with_bary):
    """Foreground pixels of tri_id in flat order: fg_pix (P,), fg_face (P,), vidx (P, 3) vertex
    indices (``faces[fg_face]``), and when ``with_bary`` the barycentrics bary (P, 3) and NDC
    depth zndc (P,) from ``table`` (N * V, 4) (rows n * V + v), in table's dtype."""
    n_views, height, width = tri_id.shape
    n_bands = (height + band_rows - 1) // band_rows
    n_tasks = n_views * n_bands
    off = np.zeros(n_tasks + 1, np.int64)
    off[1:] = np.cumsum(fg_count)
    p_total = off[n_tasks]
    fg_pix = np.empty(p_total, np.int64)
    fg_face = np.empty(p_total, np.int64)
    vidx = np.empty((p_total, 3), np.int64)
    nb = p_total if with_bary else 0
    bary = np.empty((nb, 3), table.dtype)
    zndc = np.empty(nb, table.dtype)
    for j in prange(n_tasks):
        task = order[j]
        n = task // n_bands
        b = task - n * n_bands
        row_lo = b * band_rows
        row_hi = min(height, row_lo + band_rows) - 1
        p = off[task]
        for r in range(row_lo, row_hi + 1):
            for c in range(width):
                f = tri_id[n, r, c]
                if f < 0:
                    continue
                pix = (n * height + r) * width + c
                i0 = n * num_v + faces[f, 0]
                i1 = n * num_v + faces[f, 1]
                i2 = n * num_v + faces[f, 2]
                fg_pix[p] = pix
                fg_face[p] = f
                vidx[p, 0] = faces[f, 0]
                vidx[p, 1] = faces[f, 1]
                vidx[p, 2] = faces[f, 2]
                if with_bary:
                    b0, b1, b2, zn = bary_at(table, i0, i1, i2, r, c, height, width)
                    bary[p, 0] = b0
                    bary[p, 1] = b1
                    bary[p, 2] = b2
                    zndc[p] = zn
                p += 1
    return fg_pix, fg_face, vidx, bary, zndc


def task_order(n_tasks: int) -> np.ndarray:
    """Permutation of band tasks so that numba's static split gives every thread bands spread
    over the whole image (the object rarely fills it evenly)."""
    t = max(1, numba.get_num_threads())
    return np.argsort(np.arange(n_tasks) % t, kind="stable").astype(np.int64)


def parts_per_view(n_views: int, n_threads: int) -> int:
    """Split each view's faces into this many parts so that the (view, part) tasks divide
    evenly over the threads (one part when there are plenty of views)."""
    if n_views >= 4 * n_threads:
        return 1
    return n_threads // math.gcd(n_views, n_threads)


def triangle_ids_full(clip: np.ndarray, faces: np.ndarray, height: int, width: int, band_rows: int = 8):
    """Id search: (tri_id (N, H, W) int32, depth (N, H, W) float32, fg_count (N*B,), order) for
    float32 clip (N, V, 4), int32 faces (F, 3); ``order`` is the band-task permutation
    ``compact_bary`` takes."""
    n_views = clip.shape[0]
    threads = max(1, numba.get_num_threads())
    scr, front = project_vertices(clip, height, width)
    n_parts = parts_per_view(n_views, threads)
    depth_p, id_p, fg_count = raster_parts(clip, scr, front, faces, height, width, n_parts, BLOCK_FACES, band_rows)
    if n_parts == 1:
        tri_id, depth = id_p[0], depth_p[0]
    else:
        tri_id, depth, fg_count = merge_parts(depth_p, id_p, band_rows)
    order = task_order(n_views * ((height + band_rows - 1) // band_rows))
    return tri_id, depth, fg_count, order


def triangle_ids(clip: np.ndarray, faces: np.ndarray, height: int, width: int, band_rows: int = 8):
    """(tri_id (N, H, W) int32, depth (N, H, W) float32) for float32 clip (N, V, 4), int32 faces (F, 3)."""
    tri_id, depth, _, _ = triangle_ids_full(clip, faces, height, width, band_rows)
    return tri_id, depth


def find_foreground(clip: np.ndarray, faces: np.ndarray, height: int, width: int, band_rows: int,
                    table: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """The id search and the foreground compaction of one rasterisation.

    Args:
        clip: (N, V, 4) float32 clip coordinates; faces: (F, 3) int32.
        table: (N * V, 4) clip coordinates (rows n * V + v) in the dtype the barycentrics are
            wanted in, or None for no barycentrics (they are computed in torch then).
    Returns:
        tri_id (N, H, W) int32 (-1 on background), depth (N, H, W) float32 (+inf there),
        fg_pix (P,) int64 flat pixel indices into N*H*W, fg_face (P,) int64, vidx (P, 3) int64
        (``faces[fg_face]``), and with ``table`` bary (P, 3) and zndc (P,) in its dtype
        (else empty).
    """
    n, v = clip.shape[0], clip.shape[1]
    if faces.shape[0] == 0 or n == 0:
        empty = np.zeros(0, np.int64)
        return (np.full((n, height, width), -1, np.int32), np.full((n, height, width), np.inf, np.float32),
                empty, empty.copy(), np.zeros((0, 3), np.int64), None, None)
    ids, depth, fg_count, order = triangle_ids_full(clip, faces, height, width, band_rows)
    # foreground compaction, and with a table the barycentrics' forward values, in one pass
    with_bary = table is not None
    fg_pix, fg_face, vidx, bary, zndc = compact_bary(ids, fg_count, faces, v, table if with_bary else
                                                     clip.reshape(n * v, 4), band_rows, order, with_bary)
    return ids, depth, fg_pix, fg_face, vidx, bary, zndc
