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
``antialias`` repeatedly with new colours costs two gathers and two scatter-adds. The three
steps (edge search, crossing fractions, blend) are implemented in ``reference/antialias.py``
(torch) and ``cpu/antialias.py`` (numba); this module holds what both share and the public op.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .raster import Raster

W_EPS = 1e-8  # clip w at or below this counts as behind the camera: such edges are not blended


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


def cached_neighbours(faces: torch.Tensor) -> torch.Tensor:
    """:func:`face_neighbours`, remembered for the last faces tensor (and version)."""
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


def antialias(color: torch.Tensor, rast: Raster, clip: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Blend colours across silhouette edges (the default renderer's ``antialias``).

    Args:
        color: (N, H, W, C) image rendered with ``rast`` (background already composited).
        rast: the raster of ``clip``/``faces``.
        clip: (N, V, 4) the clip coordinates that were rasterised (gradients flow into them).
        faces: (F, 3).
    Returns:
        (N, H, W, C) antialiased image, differentiable w.r.t. ``color`` and ``clip``.
        Edges of triangles with a vertex behind the camera are not blended.
    """
    from .torch_backend import default_renderer
    return default_renderer().antialias(color, rast, clip, faces)


def check_antialias_inputs(color: torch.Tensor, rast: Raster, clip: torch.Tensor) -> None:
    """Raise ValueError unless color is (N, H, W, C) and clip (N, V, 4) of ``rast``."""
    n, (h, w) = rast.num_views, rast.resolution
    if color.ndim != 4 or color.shape[:3] != (n, h, w):
        raise ValueError(f"color must be (N, H, W, C) = ({n}, {h}, {w}, C), got {tuple(color.shape)}")
    if clip.shape[:2] != (n, rast.num_vertices):
        raise ValueError(f"clip {tuple(clip.shape)} does not match the raster ({n} views, "
                         f"{rast.num_vertices} vertices)")


def cached_edge_crossings(rast: Raster, faces: torch.Tensor, find) -> EdgeCrossings:
    """``find(rast, faces)`` (an edge search), cached in ``rast.aa_cache`` for the last faces
    tensor (and version) and search function."""
    c = rast.aa_cache
    if c is None or c[0] is not faces or c[1] != faces._version or c[2] is not find:
        rast.aa_cache = c = (faces, faces._version, find, find(rast, faces))
    return c[3]
