"""Differentiable rendering: nvdiffrast's four-op functional API on the CPU (and CUDA).

    rast = rasterize(clip, faces, (H, W))          # ids by a numba z-buffer, barycentrics differentiable
    img = interpolate(attr, rast, faces)            # (N, H, W, C)
    col = texture(tex, uv_img)                      # bilinear, UV origin bottom-left
    img = antialias(img, rast, clip, faces)         # silhouette gradients
    rgba = render_rgba(mesh, cameras)               # also render_alpha / _depth / _normals

Re-rendering a fixed mesh with changing colours: keep ``rast`` and call ``interpolate`` and
``antialias`` again; gathers and the antialias edge search are cached in ``rast``.

Layout:

- public ops: ``raster.py`` (``rasterize``, :class:`Raster` with its documented dense images
  and foreground pixel list), ``ops.py`` (``interpolate``, ``barycentric_mix``, ``texture``),
  ``antialias.py``, ``shading.py`` (``render_*`` on any renderer). The functional ops run the
  default renderer; pass ``renderer=`` to ``render_*`` or call a renderer's methods for another.
- renderer objects (:class:`~fancy123.render.protocol.Renderer`, the plugins of the
  ``renderer`` group): ``torch_backend.TorchRenderer`` (``"torch"``, default; CPU and CUDA)
  and ``nvdiffrast_backend.NvdiffrastRenderer`` (``"nvdiffrast"``, CUDA only).
  ``TorchRenderer`` is the one place that chooses an implementation: the numba kernels for
  CPU tensors (unless ``cpu_kernels: false``), the torch reference otherwise.
- ``reference/``: the plain-torch implementation (device-agnostic; what CUDA runs).
- ``cpu/``: the numba CPU kernels, one file per op, each autograd Function beside its kernels.
- ``raycast.py``: triangle ids by embree ray casting, to check and benchmark the rasteriser.
"""
from .antialias import antialias
from .nvdiffrast_backend import NvdiffrastRenderer, nvdiffrast_available
from .ops import barycentric_mix, interpolate, texture
from .protocol import Renderer
from .raster import Raster, rasterize
from .shading import composite_rgba, render_alpha, render_depth, render_normals, render_rgba, shade_colors
from .torch_backend import TorchRenderer, default_renderer

__all__ = ["Raster", "rasterize", "interpolate", "barycentric_mix", "texture", "antialias", "render_rgba", "render_alpha",
           "render_depth", "render_normals", "shade_colors", "composite_rgba", "Renderer", "TorchRenderer",
           "NvdiffrastRenderer", "nvdiffrast_available", "default_renderer"]
