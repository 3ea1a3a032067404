"""Renders of a :class:`~fancy123.state.Mesh` for a batch of cameras (perspective or
orthographic), built on a renderer's ops (``renderer=None``: the default ``torch`` one):
``render_rgba`` (through ``Renderer.shade_rgba``), ``render_alpha``, ``render_depth``,
``render_normals``, and ``composite_rgba``, ``shade_rgba`` composed from the four ops."""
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
    return r.shade_rgba(mesh, rast, clip, background, antialias)


def composite_rgba(r, mesh: Mesh, rast, clip: torch.Tensor, background: Sequence[float],
                   antialias: bool) -> torch.Tensor:
    """``Renderer.shade_rgba`` composed from renderer ``r``'s four ops: (N, H, W, 4) colour of
    ``mesh`` over ``background`` with alpha = coverage, then (when ``antialias``) the
    silhouette blend. ``rast`` is ``r.rasterize(clip, mesh.faces, ...)``."""
    dtype = clip.dtype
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
