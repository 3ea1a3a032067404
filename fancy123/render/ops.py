"""``interpolate`` (vertex attributes -> images) and ``texture`` (bilinear texture lookup)."""
from __future__ import annotations

import torch

from ._fused import InterpFgFunction
from .raster import Raster, face_index_range


def _table_and_index(attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat attribute table (M, C) and each foreground pixel's corner rows in it (P, 3)."""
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
        vidx = rast.corner_index(faces) + (rast._fg_view * num_v)[:, None]
    else:
        raise ValueError(f"attr must be (V, C) or (N, V, C), got {tuple(attr.shape)}")
    if faces.numel():
        hi = face_index_range(faces)[1]  # cached per faces tensor: this runs every render
        if hi >= num_v:
            raise ValueError(f"faces index vertex {hi} but attr has {num_v} vertices")
    return table, vidx


def interpolate_fg(attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
    """Attributes at the foreground pixels only: (P, C), in the order of ``rast``'s sparse
    form (a fused numba kernel on CPU, torch ops on other devices). Args: as :func:`interpolate`."""
    from . import raster as _raster
    table, vidx = _table_and_index(attr, rast, faces)
    if attr.device.type == "cpu" and _raster.FUSED and rast._fg_pix.device.type == "cpu":
        return InterpFgFunction.apply(table, vidx, rast._fg_bary)
    bary = rast._fg_bary.to(attr.dtype)
    corners = table[vidx.reshape(-1)].view(-1, 3, table.shape[-1])  # (P, 3, C)
    return torch.einsum("pkc,pk->pc", corners, bary)


def barycentric_mix(table: torch.Tensor, vidx: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
    """``sum_j bary[p, j] * table[vidx[p, j]]`` for points on triangles.

    Args:
        table: (M, C) float attribute rows (e.g. vertex colours).
        vidx: (P, 3) int64 row indices of each point's triangle corners.
        bary: (P, 3) float barycentric weights.
    Returns:
        (P, C), differentiable w.r.t. ``table`` and ``bary`` (a fused numba kernel on CPU:
        torch's einsum lowers this to 100k-batch 3x3 matrix products).
    """
    if table.device.type == "cpu":
        return InterpFgFunction.apply(table, vidx, bary)
    return (table.index_select(0, vidx.reshape(-1)).view(*vidx.shape, -1) * bary[..., None]).sum(1)


def interpolate(attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
    """Interpolate per-vertex attributes with the raster's perspective-correct barycentrics.

    Args:
        attr: (V, C) shared by all views, or (N, V, C) per view.
        rast: from :func:`rasterize`.
        faces: (F, 3) int, the same number of triangles as rasterised (may index another
            vertex table, e.g. UV seams).
    Returns:
        (N, H, W, C), zeros on background; differentiable w.r.t. ``attr`` and, through the
        barycentrics, the clip coordinates.
    """
    return rast.scatter(interpolate_fg(attr, rast, faces))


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
    if tex.ndim != 3:
        raise ValueError(f"tex must be (H, W, C), got {tuple(tex.shape)}")
    if uv.shape[-1] != 2:
        raise ValueError(f"uv must be (..., 2), got {tuple(uv.shape)}")
    if boundary not in ("wrap", "clamp"):
        raise ValueError(f"boundary must be 'wrap' or 'clamp', got {boundary!r}")
    ht, wt, c = tex.shape
    lead = uv.shape[:-1]
    uv = uv.reshape(-1, 2).to(tex.dtype)
    x = uv[:, 0] * wt - 0.5
    y = (1 - uv[:, 1]) * ht - 0.5
    x0f = torch.floor(x.detach())
    y0f = torch.floor(y.detach())
    fx = (x - x0f)[:, None]
    fy = (y - y0f)[:, None]
    x0 = x0f.long()
    y0 = y0f.long()
    if boundary == "wrap":
        xs = (x0 % wt, (x0 + 1) % wt)
        ys = (y0 % ht, (y0 + 1) % ht)
    else:
        xs = (x0.clamp(0, wt - 1), (x0 + 1).clamp(0, wt - 1))
        ys = (y0.clamp(0, ht - 1), (y0 + 1).clamp(0, ht - 1))
    flat = tex.reshape(ht * wt, c)

    def tap(yy, xx):
        return flat[yy * wt + xx]

    top = tap(ys[0], xs[0]) * (1 - fx) + tap(ys[0], xs[1]) * fx
    bottom = tap(ys[1], xs[0]) * (1 - fx) + tap(ys[1], xs[1]) * fx
    return (top * (1 - fy) + bottom * fy).view(*lead, c)
