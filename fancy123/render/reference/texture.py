"""Bilinear texture lookup in plain torch (no mipmaps), differentiable w.r.t. the texture and
the UVs; the ``torch`` renderer's ``texture`` on every device."""
from __future__ import annotations

import torch


def texture(tex: torch.Tensor, uv: torch.Tensor, boundary: str = "wrap") -> torch.Tensor:
    """Bilinear lookup of tex (Ht, Wt, C) (row 0 = top) at uv (..., 2) (origin bottom-left,
    texel centres at (i + 0.5) / size) -> (..., C); ``boundary`` ``"wrap"`` or ``"clamp"``
    (see ``fancy123.render.texture``)."""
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
