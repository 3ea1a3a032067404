"""``interpolate`` (vertex attributes -> images), ``barycentric_mix`` (the same at arbitrary
points) and ``texture`` (bilinear texture lookup): the default renderer's ops, and the
attribute-table check every implementation shares."""
from __future__ import annotations

import torch

from .raster import Raster, face_index_range


def corner_rows(attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The flat attribute table (M, C) of ``attr`` (V, C) or (N, V, C) and each foreground
    pixel's corner rows in it (P, 3) int64; raises ValueError for mismatched shapes."""
    n = rast.num_views
    if attr.ndim == 2:
        num_v = attr.shape[0]
        table = attr
        vidx = rast.corner_index(faces)
    elif attr.ndim == 3:
        if attr.shape[0] != n:
            raise ValueError(f"attr has {attr.shape[0]} views but the raster has {n}")
        num_v = attr.shape[1]
        table = attr.reshape(n * num_v, attr.shape[2])
        vidx = rast.corner_index(faces) + (rast.fg_view * num_v)[:, None]
    else:
        raise ValueError(f"attr must be (V, C) or (N, V, C), got {tuple(attr.shape)}")
    if faces.numel():
        hi = face_index_range(faces)[1]  # cached per faces tensor: this runs every render
        if hi >= num_v:
            raise ValueError(f"faces index vertex {hi} but attr has {num_v} vertices")
    return table, vidx


def interpolate(attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
    """Interpolate per-vertex attributes with the raster's perspective-correct barycentrics.

    Args:
        attr: (V, C) shared by all views, or (N, V, C) per view.
        rast: from :func:`~fancy123.render.rasterize`.
        faces: (F, 3) int, the same number of triangles as rasterised (may index another
            vertex table, e.g. UV seams).
    Returns:
        (N, H, W, C), zeros on background; differentiable w.r.t. ``attr`` and, through the
        barycentrics, the clip coordinates.
    """
    from .torch_backend import default_renderer
    return default_renderer().interpolate(attr, rast, faces)


def barycentric_mix(table: torch.Tensor, vidx: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
    """``sum_j bary[p, j] * table[vidx[p, j]]`` for points on triangles.

    Args:
        table: (M, C) float attribute rows (e.g. vertex colours).
        vidx: (P, 3) int64 row indices of each point's triangle corners.
        bary: (P, 3) float barycentric weights.
    Returns:
        (P, C), differentiable w.r.t. ``table`` and ``bary`` (the default renderer's choice of
        implementation: a numba kernel for CPU tensors).
    """
    from .torch_backend import default_renderer
    return default_renderer().barycentric_mix(table, vidx, bary)


def texture(tex: torch.Tensor, uv: torch.Tensor, boundary: str = "wrap") -> torch.Tensor:
    """Bilinear texture lookup (no mipmaps).

    Args:
        tex: (Ht, Wt, C) texture, row 0 = top of the image.
        uv: (..., 2) texture coordinates, origin bottom-left, (0, 0) and (1, 1) at the outer
            corners of the corner texels (texel centres at (i + 0.5) / size).
        boundary: ``"wrap"`` (repeat, as nvdiffrast's default) or ``"clamp"``.
    Returns:
        (..., C), differentiable w.r.t. ``tex`` and ``uv``.
    """
    from .torch_backend import default_renderer
    return default_renderer().texture(tex, uv, boundary)
