"""Bilinear texture lookup on the CPU (numba), forward only: ``render_rgba``'s CPU path uses it
where no gradient is needed (an evaluation render), ``reference.texture`` elsewhere."""
from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True)
def texture_bilinear(tex, uv, wrap):
    """Bilinear lookup of tex (Ht, Wt, C) at uv (P, 2) (``reference.texture``'s convention), forward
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
