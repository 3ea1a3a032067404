"""Numba kernels of the CPU triangle-id search (the renderer's hot spot).

Four passes, each one parallel region (few launches: on a loaded machine every wake-up of the
worker threads costs):

1. ``setup_count``: every (view, face) is set up (screen coordinates, bounding box, depth
   plane, top-left flags) by chunks of faces, and each chunk counts its triangles per band of
   rows. Faces crossing the near plane are only flagged here; ``clip_near`` clips them in clip
   space afterwards (a rare, serial pass) into a small separate set of slots.
2. ``bin_fill``: the chunks write their slot indices into band-major lists (band by band, chunk
   by chunk, so every band lists its triangles in face order: a deterministic z tie-break).
3. ``raster_bands``: each band is rasterised by one thread with a z-buffer (edge functions in
   float64, top-left fill rule, pixel centres at +0.5, row 0 = top; wide triangles limit each
   row to the span between their edges before the exact per-pixel test), then its foreground
   pixels are counted.
4. ``compact_bary``: the foreground pixels in flat order (as ``np.flatnonzero``), their faces,
   corner rows, and the perspective-correct barycentrics and NDC depth (forward values of the
   differentiable ``_fused.BaryFunction``).

Slots: ``s = n * F + f`` for every (view n, face f); the two halves of the j-th face clipped
by the near plane live in the extra slots 2j, 2j + 1 of separate arrays, rasterised after the
primary triangles of their band.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

# geo columns (float32): x0 y0 x1 y1 x2 y2 (pixels, clockwise on screen), z0, dz/dx, dz/dy (NDC
# depth plane); edge functions are evaluated in float64 from these, identically for shared edges
_NGEO = 9
CHUNK_FACES = 4096  # faces per setup/binning task
SPAN_MIN_WIDTH = 1  # bounding boxes at least this many columns wider than one get per-row spans


@njit(cache=True, inline="always")
def _emit(geo, box, tl, s, xa, ya, za, xb, yb, zb, xc, yc, zc, height, width):
    """Write one screen triangle into slot s; leaves an empty box when it covers no pixel."""
    box[s, 0] = 1
    box[s, 1] = 0
    # round to the stored float32 first so box, flags and the raster loop see the same vertices
    xa, ya, xb, yb = np.float64(np.float32(xa)), np.float64(np.float32(ya)), np.float64(np.float32(xb)), np.float64(np.float32(yb))
    xc, yc = np.float64(np.float32(xc)), np.float64(np.float32(yc))
    area = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    if area == 0.0 or not math.isfinite(area):
        return
    if area < 0.0:  # make it clockwise on screen (y down); no culling
        xb, yb, zb, xc, yc, zc = xc, yc, zc, xb, yb, zb
        area = -area
    r0 = max(int(math.ceil(min(ya, min(yb, yc)) - 0.5)), 0)
    r1 = min(int(math.floor(max(ya, max(yb, yc)) - 0.5)), height - 1)
    c0 = max(int(math.ceil(min(xa, min(xb, xc)) - 0.5)), 0)
    c1 = min(int(math.floor(max(xa, max(xb, xc)) - 0.5)), width - 1)
    if r0 > r1 or c0 > c1:
        return
    geo[s, 0] = xa
    geo[s, 1] = ya
    geo[s, 2] = xb
    geo[s, 3] = yb
    geo[s, 4] = xc
    geo[s, 5] = yc
    inv = 1.0 / area
    geo[s, 6] = za
    geo[s, 7] = ((zb - za) * (yc - ya) - (zc - za) * (yb - ya)) * inv
    geo[s, 8] = ((zc - za) * (xb - xa) - (zb - za) * (xc - xa)) * inv
    # top-left rule for a clockwise triangle in y-down coordinates: an edge a->b is "top"
    # when horizontal and running rightwards, "left" when running upwards
    flags = 0
    if (yb == yc and xc > xb) or yc < yb:
        flags |= 1  # edge b->c (opposite a)
    if (yc == ya and xa > xc) or ya < yc:
        flags |= 2  # edge c->a
    if (ya == yb and xb > xa) or yb < ya:
        flags |= 4  # edge a->b
    tl[s] = flags
    box[s, 0] = r0
    box[s, 1] = r1
    box[s, 2] = c0
    box[s, 3] = c1


@njit(parallel=True, cache=True)
def setup_count(clip, faces, height, width, chunk, band_rows):
    """Screen triangles of every (view, face) entirely in front of the near plane.

    Args:
        clip: (N, V, 4) float32 clip coordinates; faces: (F, 3) int32.
    Returns:
        geo (N*F, 9) float32, box (N*F, 4) int32 (r0, r1, c0, c1; r0 > r1 = empty), tl (N*F,)
        int8 top-left flags, cross (N*F,) bool faces straddling the near plane z = -w (left
        empty here), counts (N, chunks per view, bands) int64 triangles per chunk and band.
    """
    n_views = clip.shape[0]
    n_faces = faces.shape[0]
    cpv = (n_faces + chunk - 1) // chunk
    n_bands = (height + band_rows - 1) // band_rows
    total = n_views * n_faces
    geo = np.empty((total, _NGEO), np.float32)
    box = np.empty((total, 4), np.int32)
    tl = np.zeros(total, np.int8)
    cross = np.zeros(total, np.bool_)
    counts = np.zeros((n_views, cpv, n_bands), np.int64)
    hw = 0.5 * width
    hh = 0.5 * height
    for task in prange(n_views * cpv):
        n = task // cpv
        k = task - n * cpv
        cnt = counts[n, k]
        for f in range(k * chunk, min(n_faces, (k + 1) * chunk)):
            t = n * n_faces + f
            box[t, 0] = 1
            box[t, 1] = 0
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            w0, w1, w2 = np.float64(clip[n, i0, 3]), np.float64(clip[n, i1, 3]), np.float64(clip[n, i2, 3])
            z0, z1, z2 = np.float64(clip[n, i0, 2]), np.float64(clip[n, i1, 2]), np.float64(clip[n, i2, 2])
            k_front = (z0 + w0 >= 0.0) + (z1 + w1 >= 0.0) + (z2 + w2 >= 0.0)
            if k_front < 3:
                cross[t] = k_front > 0
                continue
            _emit(geo, box, tl, t,
                  (clip[n, i0, 0] / w0 + 1.0) * hw, (1.0 - clip[n, i0, 1] / w0) * hh, z0 / w0,
                  (clip[n, i1, 0] / w1 + 1.0) * hw, (1.0 - clip[n, i1, 1] / w1) * hh, z1 / w1,
                  (clip[n, i2, 0] / w2 + 1.0) * hw, (1.0 - clip[n, i2, 1] / w2) * hh, z2 / w2,
                  height, width)
            if box[t, 0] <= box[t, 1]:
                for b in range(box[t, 0] // band_rows, box[t, 1] // band_rows + 1):
                    cnt[b] += 1
    return geo, box, tl, cross, counts


@njit(parallel=True, cache=True)
def bin_fill(box, counts, n_faces, chunk, band_rows):
    """Band-major slot lists: returns band offsets (N*B + 1,) and items (M,) int64, each band's
    list in slot (= face) order."""
    n_views, cpv, n_bands = counts.shape
    start = np.empty((n_views, cpv, n_bands), np.int64)
    band_off = np.empty(n_views * n_bands + 1, np.int64)
    acc = 0
    for n in range(n_views):
        for b in range(n_bands):
            band_off[n * n_bands + b] = acc
            for k in range(cpv):
                start[n, k, b] = acc
                acc += counts[n, k, b]
    band_off[n_views * n_bands] = acc
    items = np.empty(acc, np.int64)
    for task in prange(n_views * cpv):
        n = task // cpv
        k = task - n * cpv
        fill = start[n, k]
        for f in range(k * chunk, min(n_faces, (k + 1) * chunk)):
            t = n * n_faces + f
            if box[t, 0] <= box[t, 1]:
                for b in range(box[t, 0] // band_rows, box[t, 1] // band_rows + 1):
                    items[fill[b]] = t
                    fill[b] += 1
    return band_off, items


@njit(cache=True)
def clip_near(clip, faces, todo, height, width, band_rows):
    """Sutherland-Hodgman clipping of the faces ``todo`` (flat (n*F + f) indices) against the
    near plane z >= -w, fan-triangulated into extra slots 2j and 2j + 1 (a quad at most).
    Returns geo, box, tl of the extra slots, their band offsets (N*B + 1,) and items."""
    n_faces = faces.shape[0]
    n_views = clip.shape[0]
    n_bands = (height + band_rows - 1) // band_rows
    m_todo = todo.shape[0]
    geo = np.zeros((2 * m_todo, _NGEO), np.float32)
    box = np.empty((2 * m_todo, 4), np.int32)
    tl = np.zeros(2 * m_todo, np.int8)
    box[:, 0] = 1
    box[:, 1] = 0
    hw = 0.5 * width
    hh = 0.5 * height
    poly = np.empty((4, 4), np.float64)
    for j_todo in range(m_todo):
        t = todo[j_todo]
        n = t // n_faces
        f = t - n * n_faces
        m = 0
        for k in range(3):
            a = faces[f, k]
            b = faces[f, (k + 1) % 3]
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
        for j in range(1, m - 1):
            slot = 2 * j_todo + (j - 1)
            _emit(geo, box, tl, slot,
                  (poly[0, 0] / poly[0, 3] + 1.0) * hw, (1.0 - poly[0, 1] / poly[0, 3]) * hh, poly[0, 2] / poly[0, 3],
                  (poly[j, 0] / poly[j, 3] + 1.0) * hw, (1.0 - poly[j, 1] / poly[j, 3]) * hh, poly[j, 2] / poly[j, 3],
                  (poly[j + 1, 0] / poly[j + 1, 3] + 1.0) * hw, (1.0 - poly[j + 1, 1] / poly[j + 1, 3]) * hh,
                  poly[j + 1, 2] / poly[j + 1, 3], height, width)
    counts = np.zeros(n_views * n_bands, np.int64)
    for s in range(2 * m_todo):
        if box[s, 0] <= box[s, 1]:
            n = todo[s // 2] // n_faces
            for b in range(box[s, 0] // band_rows, box[s, 1] // band_rows + 1):
                counts[n * n_bands + b] += 1
    off = np.zeros(n_views * n_bands + 1, np.int64)
    for i in range(n_views * n_bands):
        off[i + 1] = off[i] + counts[i]
    items = np.empty(off[-1], np.int64)
    fill = off[:-1].copy()
    for s in range(2 * m_todo):
        if box[s, 0] <= box[s, 1]:
            n = todo[s // 2] // n_faces
            for b in range(box[s, 0] // band_rows, box[s, 1] // band_rows + 1):
                items[fill[n * n_bands + b]] = s
                fill[n * n_bands + b] += 1
    return geo, box, tl, off, items


@njit(cache=True, inline="always")
def _raster_tri(zb, ib, geo, box, tl, s, fid, row_lo, row_hi):
    """Z-test triangle slot s into rows row_lo..row_hi of one view's buffers."""
    x0, y0, x1, y1 = np.float64(geo[s, 0]), np.float64(geo[s, 1]), np.float64(geo[s, 2]), np.float64(geo[s, 3])
    x2, y2 = np.float64(geo[s, 4]), np.float64(geo[s, 5])
    za, dzx, dzy = np.float64(geo[s, 6]), np.float64(geo[s, 7]), np.float64(geo[s, 8])
    flags = tl[s]
    e0x, e0y = x2 - x1, y2 - y1
    e1x, e1y = x0 - x2, y0 - y2
    e2x, e2y = x1 - x0, y1 - y0
    r0 = max(box[s, 0], row_lo)
    r1 = min(box[s, 1], row_hi)
    c0, c1 = box[s, 2], box[s, 3]
    wide = c1 - c0 >= SPAN_MIN_WIDTH
    if wide:
        # per-row span between the edges: edge i is w_i = ex_i * (py - y_j) - ey_i * (px - x_j)
        # >= 0, i.e. px <= or >= x_j + ex_i * (py - y_j) / ey_i; estimated in float and widened
        # by a pixel, the exact test below decides
        q0 = 1.0 / e0y if e0y != 0.0 else 0.0
        q1 = 1.0 / e1y if e1y != 0.0 else 0.0
        q2 = 1.0 / e2y if e2y != 0.0 else 0.0
    for r in range(r0, r1 + 1):
        py = r + 0.5
        lo, hi = c0, c1
        if wide:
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
                m = 1e-4 + 1e-9 * (abs(xj) + abs(d))  # far above the estimate's rounding error
                if ey > 0.0:
                    fhi = min(fhi, v + m)
                elif ey < 0.0:
                    flo = max(flo, v - m)
            if not (flo <= fhi):
                continue
            lo = max(c0, int(math.ceil(flo)))
            hi = min(c1, int(math.floor(fhi)))
        # row-constant parts of the edge functions (float64: the same products for both
        # triangles of a shared edge, so no cracks or double hits)
        a0 = e0x * (py - y1)
        a1 = e1x * (py - y2)
        a2 = e2x * (py - y0)
        zy = (py - y0) * dzy
        for c in range(lo, hi + 1):
            px = c + 0.5
            w0 = a0 - e0y * (px - x1)
            w1 = a1 - e1y * (px - x2)
            w2 = a2 - e2y * (px - x0)
            # one branch for the three tests: inside, or on an edge the top-left rule keeps
            inside = ((w0 > 0.0) | ((w0 == 0.0) & ((flags & 1) != 0))) & \
                     ((w1 > 0.0) | ((w1 == 0.0) & ((flags & 2) != 0))) & \
                     ((w2 > 0.0) | ((w2 == 0.0) & ((flags & 4) != 0)))
            if inside:
                z = za + (px - x0) * dzx + zy
                if z < zb[r, c] and z <= 1.0:
                    zb[r, c] = z
                    ib[r, c] = fid


@njit(parallel=True, cache=True)
def raster_bands(geo, box, tl, band_off, items, geo2, box2, tl2, face2, off2, items2,
                 n_views, n_faces, height, width, band_rows, order):
    """Z-buffered triangle ids. Returns tri_id (N, H, W) int64 (-1 background), depth
    (N, H, W) float32 NDC z/w (+inf background; fragments with z/w > 1 are dropped) and the
    foreground pixel count of every (view, band). ``order``: task permutation (load balance)."""
    n_bands = (height + band_rows - 1) // band_rows
    tri_id = np.empty((n_views, height, width), np.int64)
    depth = np.empty((n_views, height, width), np.float32)
    fg_count = np.zeros(n_views * n_bands, np.int64)
    for j in prange(n_views * n_bands):
        task = order[j]
        n = task // n_bands
        b = task - n * n_bands
        row_lo = b * band_rows
        row_hi = min(height, row_lo + band_rows) - 1
        zb = depth[n]
        ib = tri_id[n]
        for r in range(row_lo, row_hi + 1):
            for c in range(width):
                zb[r, c] = np.inf
                ib[r, c] = -1
        base = n * n_faces
        for it in range(band_off[task], band_off[task + 1]):
            s = items[it]
            _raster_tri(zb, ib, geo, box, tl, s, s - base, row_lo, row_hi)
        for it in range(off2[task], off2[task + 1]):
            s = items2[it]
            _raster_tri(zb, ib, geo2, box2, tl2, s, face2[s] - base, row_lo, row_hi)
        k = 0
        for r in range(row_lo, row_hi + 1):
            for c in range(width):
                if ib[r, c] >= 0:
                    k += 1
        fg_count[task] = k
    return tri_id, depth, fg_count


@njit(cache=True, inline="always")
def bary_at(table, i0, i1, i2, pix, height, width):
    """Perspective-correct barycentrics and NDC depth of flat pixel ``pix`` on the triangle of
    table rows i0, i1, i2 (clip coordinates); see ``raster.perspective_barycentrics``."""
    col = pix % width
    row = (pix // width) % height
    px = (2.0 * col + 1.0) / width - 1.0
    py = 1.0 - (2.0 * row + 1.0) / height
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
    z = b0 * table[i0, 2] + b1 * table[i1, 2] + b2 * table[i2, 2]
    w = b0 * table[i0, 3] + b1 * table[i1, 3] + b2 * table[i2, 3]
    zn = z / w if abs(w) > 1e-12 else 1.0
    return b0, b1, b2, zn


@njit(parallel=True, cache=True)
def compact_bary(tri_id, fg_count, faces, num_v, table, band_rows, order, with_bary):
    """Foreground pixels of tri_id in flat order: fg_pix (P,), fg_face (P,), corner (P, 3)
    rows of ``table`` (n * V + v), and when ``with_bary`` bary (P, 3), zndc (P,) in table's dtype."""
    n_views, height, width = tri_id.shape
    n_bands = (height + band_rows - 1) // band_rows
    n_tasks = n_views * n_bands
    off = np.zeros(n_tasks + 1, np.int64)
    for i in range(n_tasks):
        off[i + 1] = off[i] + fg_count[i]
    p_total = off[n_tasks]
    fg_pix = np.empty(p_total, np.int64)
    fg_face = np.empty(p_total, np.int64)
    corner = np.empty((p_total, 3), np.int64)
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
                corner[p, 0] = i0
                corner[p, 1] = i1
                corner[p, 2] = i2
                if with_bary:
                    b0, b1, b2, zn = bary_at(table, i0, i1, i2, pix, height, width)
                    bary[p, 0] = b0
                    bary[p, 1] = b1
                    bary[p, 2] = b2
                    zndc[p] = zn
                p += 1
    return fg_pix, fg_face, corner, bary, zndc


def task_order(n_tasks: int) -> np.ndarray:
    """Permutation of band tasks so that numba's static split gives every thread bands spread
    over the whole image (the object rarely fills it evenly)."""
    t = max(1, numba.get_num_threads())
    return np.argsort(np.arange(n_tasks) % t, kind="stable").astype(np.int64)


def triangle_ids_full(clip: np.ndarray, faces: np.ndarray, height: int, width: int, band_rows: int = 8):
    """Id search: (tri_id (N, H, W) int64, depth (N, H, W) float32, fg_count, order) for float32
    clip (N, V, 4), int32 faces (F, 3)."""
    n_views, n_faces = clip.shape[0], faces.shape[0]
    chunk = max(256, min(CHUNK_FACES, -(-n_faces // (4 * max(1, numba.get_num_threads())))))
    geo, box, tl, cross, counts = setup_count(clip, faces, height, width, chunk, band_rows)
    band_off, items = bin_fill(box, counts, n_faces, chunk, band_rows)
    todo = np.flatnonzero(cross)
    geo2, box2, tl2, off2, items2 = clip_near(clip, faces, todo, height, width, band_rows)
    face2 = np.repeat(todo, 2)  # flat (n*F + f) index of each extra slot
    order = task_order(n_views * ((height + band_rows - 1) // band_rows))
    tri_id, depth, fg_count = raster_bands(geo, box, tl, band_off, items, geo2, box2, tl2, face2, off2, items2,
                                           n_views, n_faces, height, width, band_rows, order)
    return tri_id, depth, fg_count, order


def triangle_ids(clip: np.ndarray, faces: np.ndarray, height: int, width: int, band_rows: int = 8):
    """(tri_id (N, H, W) int64, depth (N, H, W) float32) for float32 clip (N, V, 4), int32 faces (F, 3)."""
    tri_id, depth, _, _ = triangle_ids_full(clip, faces, height, width, band_rows)
    return tri_id, depth
