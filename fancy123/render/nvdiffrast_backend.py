"""Renderer backend ``"nvdiffrast"``: the same four ops on ``nvdiffrast.torch`` (CUDA), and
``shade_rgba`` composed from them (``shading.composite_rgba``).

nvdiffrast's images have row 0 at the bottom (OpenGL); this wrapper flips them so that its
results follow the project's convention (row 0 = top) and match :class:`TorchRenderer`.
Its rasterizer output stores barycentrics (u, v) as the weights of corners 0 and 1.
"""
from __future__ import annotations

import importlib.util
from typing import Sequence

import torch

from .raster import Raster, check_clip_faces


def nvdiffrast_available() -> bool:
    return importlib.util.find_spec("nvdiffrast") is not None


class NvdiffrastRaster(Raster):
    """A :class:`Raster` that also holds nvdiffrast's raw (bottom-up) output for its ops."""

    def __init__(self, raw: torch.Tensor, faces: torch.Tensor, clip: torch.Tensor):
        img = torch.flip(raw, dims=[1])                   # row 0 = top
        tri_id = img[..., 3].round().long() - 1
        n, h, w = tri_id.shape
        flat = tri_id.view(-1)
        fg_pix = torch.nonzero(flat >= 0).squeeze(1)
        uv = img[..., :2].reshape(-1, 2)[fg_pix]
        bary = torch.cat([uv, 1 - uv.sum(-1, keepdim=True)], -1)
        zndc = img[..., 2].reshape(-1)[fg_pix]
        depth = torch.where(tri_id >= 0, img[..., 2], torch.full_like(img[..., 2], float("inf")))
        super().__init__(tri_id, depth.detach(), fg_pix, flat[fg_pix], bary, zndc, faces, clip)
        self.raw = raw


class NvdiffrastRenderer:
    """The four ops on nvdiffrast (renderer plugin ``"nvdiffrast"``); CUDA tensors only.

    Raises RuntimeError at construction when ``nvdiffrast`` is not importable.
    """

    name = "nvdiffrast"

    def __init__(self, cfg=None, device=None, **_):
        if not nvdiffrast_available():
            raise RuntimeError("the 'nvdiffrast' renderer needs the nvdiffrast package "
                               "(pip install git+https://github.com/NVlabs/nvdiffrast) and a CUDA GPU; "
                               "use renderer 'torch' otherwise")
        import nvdiffrast.torch as dr
        self.dr = dr
        self.cfg = cfg
        self.ctx = dr.RasterizeCudaContext(device=device)

    @staticmethod
    def _tri(faces: torch.Tensor, device) -> torch.Tensor:
        return faces.to(device=device, dtype=torch.int32).contiguous()

    def rasterize(self, clip: torch.Tensor, faces: torch.Tensor, resolution) -> NvdiffrastRaster:
        h, w = (resolution, resolution) if isinstance(resolution, int) else tuple(resolution)
        check_clip_faces(clip, faces)
        raw, _ = self.dr.rasterize(self.ctx, clip.float().contiguous(), self._tri(faces, clip.device),
                                   resolution=[int(h), int(w)])
        return NvdiffrastRaster(raw, faces.to(clip.device, torch.int64), clip)

    def interpolate(self, attr: torch.Tensor, rast: Raster, faces: torch.Tensor) -> torch.Tensor:
        raw = getattr(rast, "raw", None)
        if raw is None:
            raise ValueError("NvdiffrastRenderer.interpolate needs a raster made by NvdiffrastRenderer.rasterize")
        out, _ = self.dr.interpolate(attr.float().contiguous(), raw, self._tri(faces, raw.device))
        return torch.flip(out, dims=[1])

    def texture(self, tex: torch.Tensor, uv: torch.Tensor, boundary: str = "wrap") -> torch.Tensor:
        if uv.ndim != 4:
            raise ValueError(f"nvdiffrast texture needs uv images (N, H, W, 2), got {tuple(uv.shape)}")
        # our v runs bottom-up while nvdiffrast's runs along texture rows (row 0 = top)
        uv_dr = torch.stack([uv[..., 0], 1 - uv[..., 1]], -1).float().contiguous()
        tex_b = tex[None].float().expand(uv.shape[0], -1, -1, -1).contiguous()
        return self.dr.texture(tex_b, uv_dr, filter_mode="linear", boundary_mode=boundary)

    def antialias(self, color: torch.Tensor, rast: Raster, clip: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
        raw = getattr(rast, "raw", None)
        if raw is None:
            raise ValueError("NvdiffrastRenderer.antialias needs a raster made by NvdiffrastRenderer.rasterize")
        out = self.dr.antialias(torch.flip(color, dims=[1]).float().contiguous(), raw, clip.float().contiguous(),
                                self._tri(faces, raw.device))
        return torch.flip(out, dims=[1])

    def shade_rgba(self, mesh, rast: Raster, clip: torch.Tensor, background: Sequence[float],
                   antialias: bool) -> torch.Tensor:
        """See :func:`fancy123.render.render_rgba` (the composition of the four ops)."""
        from .shading import composite_rgba
        return composite_rgba(self, mesh, rast, clip, background, antialias)

    def __repr__(self) -> str:
        return "NvdiffrastRenderer()"
