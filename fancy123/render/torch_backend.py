"""The ``torch`` renderer (the default): the one place that chooses between the numba CPU
kernels (``cpu/``) and the plain-torch reference (``reference/``).

For CPU tensors it runs the CPU kernels unless its config says ``cpu_kernels: false``; for
other devices (CUDA) the reference. The triangle-id search is always the numba z-buffer on the
CPU (CUDA clip coordinates are copied over and the ids copied back); everything
differentiable stays on the input's device. Both choices give the same images and gradients
(to rounding; tests compare two renderers, with and without the kernels).
"""
from __future__ import annotations

from typing import Sequence

import torch

from .antialias import cached_edge_crossings, check_antialias_inputs
from .cpu import antialias as cpu_antialias
from .cpu import barycentrics as cpu_barycentrics
from .cpu import composite as cpu_composite
from .cpu import interpolate as cpu_interpolate
from .cpu import raster as cpu_raster
from .ops import corner_rows
from .raster import Raster, check_clip_faces, faces_int32, image_size
from .reference import antialias as ref_antialias
from .reference import interpolate as ref_interpolate
from .reference import raster as ref_raster
from .reference.texture import texture as ref_texture

BAND_ROWS = 8  # rows per task of the merge and compaction passes: enough tasks to keep both cores busy


def _setting(cfg, key: str, default):
    """``cfg.key`` of a config node, mapping or dataclass (``default`` when absent)."""
    if cfg is None:
        return default
    if hasattr(cfg, "get"):
        return cfg.get(key, default)
    return getattr(cfg, key, default)


class TorchRenderer:
    """The ops of ``fancy123.render`` as methods (renderer plugin ``"torch"``); CPU and CUDA.

    ``cfg``: its settings (``builtins.renderers.TorchRendererConfig``, or a node / mapping
    with its keys): ``cpu_kernels`` (default true) picks the numba kernels for CPU tensors;
    the keyword ``cpu_kernels`` overrides it.
    """

    name = "torch"

    def __init__(self, cfg=None, *, cpu_kernels: bool | None = None, **_):
        self.cfg = cfg
        self.cpu_kernels = bool(_setting(cfg, "cpu_kernels", True) if cpu_kernels is None else cpu_kernels)

    def uses_cpu_kernels(self, t: torch.Tensor) -> bool:
        """Whether ops on tensor ``t`` run the numba kernels (else the torch reference)."""
        return self.cpu_kernels and t.device.type == "cpu"

    # -- the four ops ----------------------------------------------------------------------
    def rasterize(self, clip: torch.Tensor, faces: torch.Tensor, resolution: int | tuple[int, int]) -> Raster:
        """See :func:`fancy123.render.rasterize`."""
        h, w = image_size(resolution)
        check_clip_faces(clip, faces)
        n, v = clip.shape[:2]
        device = clip.device
        faces = faces.to(device=device, dtype=torch.int64)
        kernels = self.uses_cpu_kernels(clip)
        table = clip.reshape(n * v, 4)
        cnp = clip.detach().to("cpu", torch.float32).contiguous().numpy()
        ids, depth, fg_pix, fg_face, vidx, b_np, z_np = cpu_raster.find_foreground(
            cnp, faces_int32(faces), h, w, BAND_ROWS, table.detach().contiguous().numpy() if kernels else None)
        tri_id = torch.from_numpy(ids).to(device)
        depth_t = torch.from_numpy(depth).to(device)
        fg_pix_t = torch.from_numpy(fg_pix).to(device)
        fg_face_t = torch.from_numpy(fg_face).to(device)
        vidx_t = torch.from_numpy(vidx).to(device)                     # (P, 3) faces[fg_face]
        if kernels:
            pre = ((torch.from_numpy(b_np), torch.from_numpy(z_np)) if b_np is not None
                   else (torch.zeros(0, 3, dtype=clip.dtype), torch.zeros(0, dtype=clip.dtype)))
            bary, zndc = cpu_barycentrics.foreground_barycentrics(table, vidx_t, fg_pix_t, h, w, pre, v)
        else:
            bary, zndc = ref_raster.foreground_barycentrics(table, vidx_t, fg_pix_t, h, w, v)
        return Raster(tri_id, depth_t, fg_pix_t, fg_face_t, bary, zndc, faces, clip, corner_index=vidx_t)

    def interpolate(self, attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
        """See :func:`fancy123.render.interpolate`."""
        return rast.scatter(self.interpolate_fg(attr, rast, faces))

    def interpolate_fg(self, attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
        """:meth:`interpolate` at the foreground pixels only: (P, C), in ``rast.fg_pix`` order."""
        table, vidx = corner_rows(attr, rast, faces)
        if self.uses_cpu_kernels(attr) and rast.fg_pix.device.type == "cpu":
            return cpu_interpolate.interpolate_fg(table, vidx, rast.fg_bary)
        return ref_interpolate.interpolate_fg(table, vidx, rast.fg_bary)

    def barycentric_mix(self, table: torch.Tensor, vidx: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
        """See :func:`fancy123.render.barycentric_mix`."""
        if self.uses_cpu_kernels(table):
            return cpu_interpolate.interpolate_fg(table, vidx, bary)
        return ref_interpolate.barycentric_mix(table, vidx, bary)

    def texture(self, tex: torch.Tensor, uv: torch.Tensor, boundary: str = "wrap") -> torch.Tensor:
        """See :func:`fancy123.render.texture` (torch on every device)."""
        return ref_texture(tex, uv, boundary)

    def antialias(self, color: torch.Tensor, rast: Raster, clip: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        """See :func:`fancy123.render.antialias`."""
        check_antialias_inputs(color, rast, clip)
        n, (h, w) = rast.num_views, rast.resolution
        ec = self.edge_crossings(rast, faces)
        flat = color.reshape(n * h * w, color.shape[-1])
        t = self.crossing_fraction(ec, clip, (h, w)).to(color.dtype)
        impl = cpu_antialias if self.uses_cpu_kernels(color) else ref_antialias
        return impl.blend_pairs(flat, t, ec.near, ec.far).view_as(color)

    # -- antialias steps and the one-pass RGBA render ------------------------------------------
    def edge_crossings(self, rast: Raster, faces: torch.Tensor):
        """The silhouette edge search of ``rast`` (cached in it): EdgeCrossings (Q,) fields."""
        find = cpu_antialias.find_edge_crossings if self.uses_cpu_kernels(rast.fg_pix) \
            else ref_antialias.find_edge_crossings
        return cached_edge_crossings(rast, faces, find)

    def crossing_fraction(self, ec, clip: torch.Tensor, resolution: tuple[int, int]) -> torch.Tensor:
        """Where each pair's edge crosses the segment between its pixel centres, in [0, 1] from
        the near centre (Q,), differentiable w.r.t. ``clip`` (N, V, 4)."""
        impl = cpu_antialias if self.uses_cpu_kernels(clip) else ref_antialias
        return impl.crossing_fraction(ec, clip, resolution)

    def shade_rgba(self, mesh, rast: Raster, clip: torch.Tensor, background: Sequence[float],
                   antialias: bool) -> torch.Tensor:
        """See :func:`fancy123.render.render_rgba`: on CPU tensors one numba pass
        (``cpu/composite.py``), else the composition of the four ops."""
        if self.uses_cpu_kernels(clip):
            return cpu_composite.shade_rgba(mesh, rast, clip, background, antialias, self.edge_crossings)
        from .shading import composite_rgba
        return composite_rgba(self, mesh, rast, clip, background, antialias)

    def __repr__(self) -> str:
        return "TorchRenderer()" if self.cpu_kernels else "TorchRenderer(cpu_kernels=False)"


_DEFAULT: TorchRenderer | None = None


def default_renderer() -> TorchRenderer:
    """The renderer of the functional ops (``fancy123.render.rasterize`` etc.): a
    :class:`TorchRenderer` with the default settings."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = TorchRenderer()
    return _DEFAULT
