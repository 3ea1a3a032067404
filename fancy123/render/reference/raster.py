"""Perspective-correct barycentrics in plain torch (the reference; ``cpu/barycentrics.py`` is
the CPU fast path), recomputed from the clip coordinates of each foreground pixel's triangle so
that gradients flow to vertex positions. Device-agnostic: the ``torch`` renderer uses it on
CUDA tensors."""
from __future__ import annotations

import torch


def pixel_ndc(flat_pix: torch.Tensor, height: int, width: int, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """NDC (x, y) of pixel centres for flat pixel indices (P,) int64 into (N, H, W); each (P,)."""
    col = (flat_pix % width).to(dtype)
    row = ((flat_pix // width) % height).to(dtype)
    return (2 * col + 1) / width - 1, 1 - (2 * row + 1) / height


def perspective_barycentrics(tri_clip: torch.Tensor, px: torch.Tensor, py: torch.Tensor
                             ) -> tuple[torch.Tensor, torch.Tensor]:
    """Perspective-correct barycentrics of NDC points on triangles given in clip space.

    The point ``sum b_i c_i`` projects to (px, py) when ``sum b_i (x_i - px w_i) = 0`` and
    ``sum b_i (y_i - py w_i) = 0``, so b is the normalised cross product of those two
    rows. This never divides by a vertex's w, so it is valid for triangles crossing the
    near plane too.

    Args:
        tri_clip: (P, 3, 4) clip coordinates of each pixel's triangle.
        px, py: (P,) pixel-centre NDC coordinates.
    Returns:
        bary (P, 3) (1/3 each where the triangle is degenerate, never NaN) and
        zndc (P,) = z / w at the pixel.
    """
    a = tri_clip[..., 0] - px[:, None] * tri_clip[..., 3]
    d = tri_clip[..., 1] - py[:, None] * tri_clip[..., 3]
    u = torch.stack([a[:, 1] * d[:, 2] - a[:, 2] * d[:, 1],
                     a[:, 2] * d[:, 0] - a[:, 0] * d[:, 2],
                     a[:, 0] * d[:, 1] - a[:, 1] * d[:, 0]], -1)
    s = u.sum(-1, keepdim=True)
    ok = s.abs() > torch.finfo(s.dtype).tiny * 1e6
    # double where: the unused branch must not produce inf/NaN gradients
    bary = torch.where(ok, u / torch.where(ok, s, torch.ones_like(s)), torch.full_like(u, 1.0 / 3.0))
    z = (bary * tri_clip[..., 2]).sum(-1)
    w = (bary * tri_clip[..., 3]).sum(-1)
    w_ok = w.abs() > 1e-12
    zndc = torch.where(w_ok, z / torch.where(w_ok, w, torch.ones_like(w)), torch.ones_like(z))
    return bary, zndc


def foreground_barycentrics(table: torch.Tensor, vidx: torch.Tensor, fg_pix: torch.Tensor, height: int, width: int,
                            num_v: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Barycentrics (P, 3) and NDC depth (P,) of the foreground pixels fg_pix (P,) int64 (into
    N*H*W) on their triangles' corners vidx (P, 3) int64, from ``table`` (N * V, 4) clip
    coordinates (rows n * V + v, ``num_v`` = V); differentiable w.r.t. ``table``."""
    corner = vidx + (fg_pix // (height * width))[:, None] * num_v               # rows of table
    px, py = pixel_ndc(fg_pix, height, width, table.dtype)
    return perspective_barycentrics(table[corner.reshape(-1)].view(-1, 3, 4), px, py)
