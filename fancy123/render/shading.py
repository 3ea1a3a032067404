"""Convenience renders of a :class:`~fancy123.state.Mesh` for a batch of cameras
(perspective or orthographic), built on the four renderer ops."""
from __future__ import annotations

from typing import Sequence

import torch

from ..cameras import Cameras
from ..state import Mesh

UNTEXTURED_GREY = 0.7  # colour of meshes that have neither vertex colours nor a texture


def _renderer(renderer):
    if renderer is None:
        from .torch_backend import default_renderer
        return default_renderer()
    return renderer


def _raster(mesh: Mesh, cameras: Cameras, renderer):
    r = _renderer(renderer)
    clip = cameras.to_clip(mesh.vertices.to(cameras.world_to_cam.dtype))
    return r, clip, r.rasterize(clip, mesh.faces, cameras.resolution)


def shade_colors(mesh: Mesh, rast, renderer=None) -> torch.Tensor:
    """(N, H, W, 3) surface colour: vertex colours, else the UV texture, else flat grey;
    undefined (not composited) on background."""
    r = _renderer(renderer)
    if mesh.vertex_colors is not None:
        return r.interpolate(mesh.vertex_colors, rast, mesh.faces)
    if mesh.uv is not None and mesh.texture is not None:
        return r.texture(mesh.texture, r.interpolate(mesh.uv, rast, mesh.faces))
    n, (h, w) = rast.num_views, rast.resolution
    return torch.full((n, h, w, 3), UNTEXTURED_GREY, dtype=mesh.vertices.dtype, device=mesh.device)


def render_rgba(mesh: Mesh, cameras: Cameras, background: Sequence[float] = (1.0, 1.0, 1.0),
                antialias: bool = True, renderer=None) -> torch.Tensor:
    """Colour renders (N, H, W, 4): rgb composited on ``background``, alpha = coverage
    (antialiased at silhouettes when ``antialias``). Differentiable w.r.t. vertex positions,
    vertex colours and texture."""
    r, clip, rast = _raster(mesh, cameras, renderer)
    dtype = clip.dtype
    if _fused(r, clip):
        return _render_rgba_fused(mesh, clip, rast, background, antialias)
    bg = torch.as_tensor(background, dtype=dtype, device=clip.device)
    bg4 = torch.cat([bg, bg.new_zeros(1)])
    empty = (~rast.mask)[..., None].to(dtype)
    if mesh.vertex_colors is not None:
        # colour and alpha in one interpolation: a constant-1 channel interpolates to exactly the
        # barycentric sum (1) on the foreground and 0 on background, so no mask multiply or cat
        attr = torch.cat([mesh.vertex_colors.to(dtype), torch.ones_like(mesh.vertex_colors[:, :1], dtype=dtype)], -1)
        img = r.interpolate(attr, rast, mesh.faces) + empty * bg4
    else:
        rgb = shade_colors(mesh, rast, r).to(dtype)
        mask = 1 - empty
        img = torch.cat([rgb * mask, mask], -1) + empty * bg4
    return r.antialias(img, rast, clip, mesh.faces) if antialias else img


def _fused(r, clip: torch.Tensor) -> bool:
    """Whether the default renderer's fused CPU kernels can render this (same results as the
    four-op composition; tests check it)."""
    from . import raster as _raster
    from .torch_backend import TorchRenderer
    return type(r) is TorchRenderer and clip.device.type == "cpu" and _raster.FUSED


def _shade_fg(mesh: Mesh, rast, dtype) -> torch.Tensor:
    """Surface colour at the foreground pixels only (P, 3), as :func:`shade_colors`."""
    from .ops import interpolate_fg, texture
    if mesh.vertex_colors is not None:
        return interpolate_fg(mesh.vertex_colors.to(dtype), rast, mesh.faces)
    if mesh.uv is not None and mesh.texture is not None:
        uv = interpolate_fg(mesh.uv, rast, mesh.faces)
        if torch.is_grad_enabled() and (uv.requires_grad or mesh.texture.requires_grad):
            return texture(mesh.texture, uv).to(dtype)
        from ._fused import texture_bilinear
        tex = mesh.texture.detach().contiguous()
        return torch.from_numpy(texture_bilinear(tex.numpy(), uv.detach().to(tex.dtype).contiguous().numpy(),
                                                 True)).to(dtype)
    return torch.full((rast._fg_pix.shape[0], 3), UNTEXTURED_GREY, dtype=dtype)


def _render_rgba_fused(mesh: Mesh, clip: torch.Tensor, rast, background, antialias: bool) -> torch.Tensor:
    """render_rgba on CPU tensors: shading on the foreground pixels only, then compositing
    and the antialias blend in one numba pass over the image (and one back)."""
    from ._fused import CompositeAAFunction, VertexColorRGBAFunction
    from .antialias import _W_EPS, crossing_fraction, edge_crossings
    dtype = clip.dtype
    n, (h, w) = rast.num_views, rast.resolution
    bg = torch.as_tensor(background, dtype=dtype)
    if mesh.vertex_colors is not None:
        # one autograd node for the whole render (the common case of the enhancers' losses)
        ec = edge_crossings(rast, mesh.faces) if antialias else None
        table = clip.reshape(n * rast.num_vertices, 4)
        out = VertexColorRGBAFunction.apply(table, mesh.vertex_colors.to(dtype), rast, ec, bg, _W_EPS)
        return out.view(n, h, w, 4)
    fg = _shade_fg(mesh, rast, dtype)
    if antialias:
        ec = edge_crossings(rast, mesh.faces)
        t = crossing_fraction(ec, clip, (h, w)).to(dtype)
        near, far, near_fg, far_fg = ec.near, ec.far, ec.near_fg, ec.far_fg  # the CPU search fills the rows
    else:
        t = torch.zeros(0, dtype=dtype)
        near = far = near_fg = far_fg = torch.zeros(0, dtype=torch.int64)
    out = CompositeAAFunction.apply(fg, t, rast._fg_pix, n * h * w, w, bg, near, far, near_fg, far_fg)
    return out.view(n, h, w, 4)


def render_alpha(mesh: Mesh, cameras: Cameras, antialias: bool = True, renderer=None) -> torch.Tensor:
    """Coverage (N, H, W) in [0, 1]; antialiased (so differentiable w.r.t. the outline)."""
    r, clip, rast = _raster(mesh, cameras, renderer)
    mask = rast.mask[..., None].to(clip.dtype)
    if antialias:
        mask = r.antialias(mask, rast, clip, mesh.faces)
    return mask[..., 0]


def render_depth(mesh: Mesh, cameras: Cameras, renderer=None) -> torch.Tensor:
    """Camera-space depth (N, H, W): distance along the viewing axis (-z_cam), perspective-
    correctly interpolated; **0 on background**."""
    r, _, rast = _raster(mesh, cameras, renderer)
    depth = -cameras.to_camera(mesh.vertices.to(cameras.world_to_cam.dtype))[..., 2:3]  # (N, V, 1)
    return r.interpolate(depth, rast, mesh.faces)[..., 0]


def render_normals(mesh: Mesh, cameras: Cameras, space: str = "world", renderer=None) -> torch.Tensor:
    """Interpolated area-weighted vertex normals (N, H, W, 3), unit length on the foreground,
    zeros on background. ``space="camera"`` gives OpenGL camera axes (x right, y up, +z toward
    the camera)."""
    if space not in ("world", "camera"):
        raise ValueError(f"space must be 'world' or 'camera', got {space!r}")
    r, _, rast = _raster(mesh, cameras, renderer)
    vn = mesh.vertex_normals().to(cameras.world_to_cam.dtype)
    if space == "camera":
        vn = vn[None] @ cameras.world_to_cam[:, :3, :3].transpose(1, 2)  # (N, V, 3)
    n = r.interpolate(vn, rast, mesh.faces)
    return torch.nn.functional.normalize(n, dim=-1, eps=1e-12) * rast.mask[..., None]
