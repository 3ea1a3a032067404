"""The ``Renderer`` protocol: what a renderer plugin provides (``fancy123_register_renderers``).

A renderer is an object with the four ops of ``fancy123.render`` as methods, plus
``shade_rgba`` for ``render_rgba``; the enhancers and the evaluation only ever call these
(``ctx.renderer``). ``shading.composite_rgba`` composes ``shade_rgba`` from the four ops, so a
new backend can delegate to it. The built-ins are ``torch_backend.TorchRenderer`` (``"torch"``)
and ``nvdiffrast_backend.NvdiffrastRenderer`` (``"nvdiffrast"``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, Sequence, runtime_checkable

import torch

if TYPE_CHECKING:
    from ..state import Mesh
    from .raster import Raster


@runtime_checkable
class Renderer(Protocol):
    """A differentiable rasteriser (images row 0 = top, OpenGL clip space)."""

    name: str

    def rasterize(self, clip: torch.Tensor, faces: torch.Tensor, resolution: int | tuple[int, int]) -> Raster:
        """clip (N, V, 4) float, faces (F, 3) int -> :class:`~fancy123.render.raster.Raster`."""
        ...

    def interpolate(self, attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
        """attr (V, C) or (N, V, C) -> (N, H, W, C), zeros on background."""
        ...

    def texture(self, tex: torch.Tensor, uv: torch.Tensor, boundary: str = "wrap") -> torch.Tensor:
        """tex (Ht, Wt, C), uv (..., 2) (origin bottom-left) -> (..., C), bilinear."""
        ...

    def antialias(self, color: torch.Tensor, rast: Raster, clip: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        """color (N, H, W, C) -> (N, H, W, C) blended across silhouette edges."""
        ...

    def shade_rgba(self, mesh: Mesh, rast: Raster, clip: torch.Tensor, background: Sequence[float],
                   antialias: bool) -> torch.Tensor:
        """The RGBA image (N, H, W, 4) of ``mesh`` rasterised as ``rast`` from ``clip``: surface
        colour composited on ``background``, alpha = coverage (antialiased when asked)."""
        ...
