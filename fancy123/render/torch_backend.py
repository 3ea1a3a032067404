"""The default renderer backend: numba id search on the CPU + torch for everything
differentiable (works on CPU and CUDA tensors)."""
from __future__ import annotations

import torch

from .antialias import antialias
from .ops import interpolate, texture
from .raster import Raster, rasterize


class TorchRenderer:
    """The four ops of ``fancy123.render`` as methods (renderer plugin ``"torch"``)."""

    name = "torch"

    def __init__(self, cfg=None, **_):
        self.cfg = cfg

    def rasterize(self, clip: torch.Tensor, faces: torch.Tensor, resolution) -> Raster:
        return rasterize(clip, faces, resolution)

    def interpolate(self, attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
        return interpolate(attr, rast, faces)

    def texture(self, tex: torch.Tensor, uv: torch.Tensor, boundary: str = "wrap") -> torch.Tensor:
        return texture(tex, uv, boundary)

    def antialias(self, color: torch.Tensor, rast: Raster, clip: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        return antialias(color, rast, clip, faces)

    def __repr__(self) -> str:
        return "TorchRenderer()"


_DEFAULT: TorchRenderer | None = None


def default_renderer() -> TorchRenderer:
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = TorchRenderer()
    return _DEFAULT
