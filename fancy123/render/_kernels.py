"""Numba kernels of the CPU triangle-id search (the renderer's hot spot).

Every (view, face) is set up once in parallel (screen coordinates, bounding box, depth plane,
top-left flags), triangles crossing the near plane are clipped in clip space (a rare, serial
pass), the resulting screen triangles are binned into horizontal bands of rows, and each
band is rasterised by one thread with a z-buffer (edge functions in float64, top-left fill
rule, pixel centres at +0.5, row 0 = top). Nothing here is differentiable: the barycentrics
are recomputed in torch from the clip coordinates of the triangle found (``raster.py``).

Slots: ``s = n * F + f`` for every (view n, face f), plus one extra slot ``N * F + j`` for the
second half of the j-th face clipped by the near plane (a clipped triangle is a quad at most).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# geo columns (float32): x0 y0 x1 y1 x2 y2 (pixels, clockwise on screen), z0, dz/dx, dz/dy (NDC
# depth plane); edge functions are evaluated in float64 from these, identically for shared edges
_NGEO = 9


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
def near_crossing(clip, faces):
    """(N*F,) bool: faces straddling the near plane z = -w (some corners in front, some behind)."""
    n_views = clip.shape[0]
    n_faces = faces.shape[0]
    out = np.zeros(n_views * n_faces, np.bool_)
    for t in prange(n_views * n_faces):
        n = t // n_faces
        f = t - n * n_faces
        k = 0
        for j in range(3):
            v = faces[f, j]
            if clip[n, v, 2] + clip[n, v, 3] >= 0.0:
                k += 1
        out[t] = 0 < k < 3
    return out


@njit(parallel=True, cache=True)
def setup_triangles(clip, faces, height, width, n_extra):
    """Screen triangles of every (view, face) entirely in front of the near plane.

    Args:
        clip: (N, V, 4) float32 clip coordinates; faces: (F, 3) int32;
        n_extra: slots to reserve after the N*F primary ones (second halves of clipped faces).
    Returns:
        geo (N*F + n_extra, 9) float32, box (.., 4) int32 (r0, r1, c0, c1; r0 > r1 = empty),
        tl (..,) int8 top-left flags. Faces crossing the near plane are left empty here.
    """
    n_views = clip.shape[0]
    n_faces = faces.shape[0]
    total = n_views * n_faces
    geo = np.empty((total + n_extra, _NGEO), np.float32)
    box = np.empty((total + n_extra, 4), np.int32)
    tl = np.zeros(total + n_extra, np.int8)
    hw = 0.5 * width
    hh = 0.5 * height
    for t in prange(total + n_extra):
        box[t, 0] = 1
        box[t, 1] = 0
        if t >= total:
            continue
        n = t // n_faces
        f = t - n * n_faces
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        w0, w1, w2 = np.float64(clip[n, i0, 3]), np.float64(clip[n, i1, 3]), np.float64(clip[n, i2, 3])
        z0, z1, z2 = np.float64(clip[n, i0, 2]), np.float64(clip[n, i1, 2]), np.float64(clip[n, i2, 2])
        if z0 + w0 < 0.0 or z1 + w1 < 0.0 or z2 + w2 < 0.0:
            continue
        _emit(geo, box, tl, t,
              (clip[n, i0, 0] / w0 + 1.0) * hw, (1.0 - clip[n, i0, 1] / w0) * hh, z0 / w0,
              (clip[n, i1, 0] / w1 + 1.0) * hw, (1.0 - clip[n, i1, 1] / w1) * hh, z1 / w1,
              (clip[n, i2, 0] / w2 + 1.0) * hw, (1.0 - clip[n, i2, 1] / w2) * hh, z2 / w2,
              height, width)
    return geo, box, tl


@njit(cache=True)
def clip_near(clip, faces, todo, geo, box, tl, height, width):
    """Sutherland-Hodgman clipping of the faces ``todo`` (flat (n*F + f) indices) against the
    near plane z >= -w, fan-triangulated into slot t and extra slot N*F + j."""
    n_faces = faces.shape[0]
    total = clip.shape[0] * n_faces
    hw = 0.5 * width
    hh = 0.5 * height
    poly = np.empty((4, 4), np.float64)
    for j_todo in range(todo.shape[0]):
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
            slot = t if j == 1 else total + j_todo
            _emit(geo, box, tl, slot,
                  (poly[0, 0] / poly[0, 3] + 1.0) * hw, (1.0 - poly[0, 1] / poly[0, 3]) * hh, poly[0, 2] / poly[0, 3],
                  (poly[j, 0] / poly[j, 3] + 1.0) * hw, (1.0 - poly[j, 1] / poly[j, 3]) * hh, poly[j, 2] / poly[j, 3],
                  (poly[j + 1, 0] / poly[j + 1, 3] + 1.0) * hw, (1.0 - poly[j + 1, 1] / poly[j + 1, 3]) * hh,
                  poly[j + 1, 2] / poly[j + 1, 3], height, width)


@njit(cache=True, inline="always")
def _slot_face(s, total, todo):
    """Flat (n*F + f) index of slot s."""
    return s if s < total else todo[s - total]


@njit(parallel=True, cache=True)
def bin_triangles(box, todo, n_views, n_faces, height, band_rows):
    """Bucket non-empty slots by (view, band). Returns offsets (N*B + 1,) and items (M,) of
    slot indices, each band's list in slot order (so the z-test tie-break is deterministic)."""
    n_bands = (height + band_rows - 1) // band_rows
    total = n_views * n_faces
    counts = np.zeros((n_views, n_bands), np.int64)
    for n in prange(n_views):
        for s in range(n * n_faces, (n + 1) * n_faces):
            if box[s, 0] <= box[s, 1]:
                for b in range(box[s, 0] // band_rows, box[s, 1] // band_rows + 1):
                    counts[n, b] += 1
        for j in range(todo.shape[0]):
            s = total + j
            if todo[j] // n_faces == n and box[s, 0] <= box[s, 1]:
                for b in range(box[s, 0] // band_rows, box[s, 1] // band_rows + 1):
                    counts[n, b] += 1
    flat = counts.reshape(-1)
    offsets = np.zeros(flat.shape[0] + 1, np.int64)
    for i in range(flat.shape[0]):
        offsets[i + 1] = offsets[i] + flat[i]
    items = np.empty(offsets[-1], np.int64)
    for n in prange(n_views):
        fill = offsets[n * n_bands:(n + 1) * n_bands].copy()
        for s in range(n * n_faces, (n + 1) * n_faces):
            if box[s, 0] <= box[s, 1]:
                for b in range(box[s, 0] // band_rows, box[s, 1] // band_rows + 1):
                    items[fill[b]] = s
                    fill[b] += 1
        for j in range(todo.shape[0]):
            s = total + j
            if todo[j] // n_faces == n and box[s, 0] <= box[s, 1]:
                for b in range(box[s, 0] // band_rows, box[s, 1] // band_rows + 1):
                    items[fill[b]] = s
                    fill[b] += 1
    return offsets, items


@njit(parallel=True, cache=True)
def raster_bands(geo, box, tl, offsets, items, todo, n_views, n_faces, height, width, band_rows):
    """Z-buffered triangle ids. Returns tri_id (N, H, W) int32 (-1 background) and depth
    (N, H, W) float32 NDC z/w (+inf background); fragments with z/w > 1 are dropped."""
    n_bands = (height + band_rows - 1) // band_rows
    total = n_views * n_faces
    tri_id = np.full((n_views, height, width), -1, np.int32)
    depth = np.full((n_views, height, width), np.inf, np.float32)
    for task in prange(n_views * n_bands):
        n = task // n_bands
        b = task - n * n_bands
        row_lo = b * band_rows
        row_hi = min(height, row_lo + band_rows) - 1
        zb = depth[n]
        ib = tri_id[n]
        for it in range(offsets[task], offsets[task + 1]):
            s = items[it]
            fid = _slot_face(s, total, todo) - n * n_faces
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
            for r in range(r0, r1 + 1):
                py = r + 0.5
                for c in range(c0, c1 + 1):
                    px = c + 0.5
                    w0 = e0x * (py - y1) - e0y * (px - x1)
                    if w0 < 0.0 or (w0 == 0.0 and (flags & 1) == 0):
                        continue
                    w1 = e1x * (py - y2) - e1y * (px - x2)
                    if w1 < 0.0 or (w1 == 0.0 and (flags & 2) == 0):
                        continue
                    w2 = e2x * (py - y0) - e2y * (px - x0)
                    if w2 < 0.0 or (w2 == 0.0 and (flags & 4) == 0):
                        continue
                    z = za + (px - x0) * dzx + (py - y0) * dzy
                    if z < zb[r, c] and z <= 1.0:
                        zb[r, c] = z
                        ib[r, c] = fid
    return tri_id, depth


def triangle_ids(clip: np.ndarray, faces: np.ndarray, height: int, width: int, band_rows: int = 8):
    """(tri_id (N, H, W) int32, depth (N, H, W) float32) for float32 clip (N, V, 4), int32 faces (F, 3)."""
    n_views, n_faces = clip.shape[0], faces.shape[0]
    todo = np.flatnonzero(near_crossing(clip, faces))
    geo, box, tl = setup_triangles(clip, faces, height, width, todo.size)
    if todo.size:
        clip_near(clip, faces, todo, geo, box, tl, height, width)
    offsets, items = bin_triangles(box, todo, n_views, n_faces, height, band_rows)
    return raster_bands(geo, box, tl, offsets, items, todo, n_views, n_faces, height, width, band_rows)
