"""Differentiable rendering: nvdiffrast's four-op functional API on the CPU (and CUDA).

    rast = rasterize(clip, faces, (H, W))          # ids by a numba z-buffer, barycentrics in torch
    img = interpolate(attr, rast, faces)            # (N, H, W, C)
    col = texture(tex, uv_img)                      # bilinear, UV origin bottom-left
    img = antialias(img, rast, clip, faces)         # silhouette gradients

Re-rendering a fixed mesh with changing colours: keep ``rast`` and call ``interpolate`` and
``antialias`` again; gathers and the antialias edge search are cached in ``rast``.
Backends with these ops as methods: :class:`TorchRenderer` (``"torch"``, default) and
:class:`NvdiffrastRenderer` (``"nvdiffrast"``, CUDA only).
"""
from .antialias import antialias
from .nvdiffrast_backend import NvdiffrastRenderer, nvdiffrast_available
from .ops import barycentric_mix, interpolate, texture
from .raster import Raster, rasterize
from .shading import render_alpha, render_depth, render_normals, render_rgba, shade_colors
from .torch_backend import TorchRenderer, default_renderer

__all__ = ["Raster", "rasterize", "interpolate", "barycentric_mix", "texture", "antialias", "render_rgba", "render_alpha",
           "render_depth", "render_normals", "shade_colors", "TorchRenderer", "NvdiffrastRenderer",
           "nvdiffrast_available", "default_renderer"]
