"""What the optimisation looks up each iteration, computed once before the loop.

The mesh is fixed, so its rasterisation, visibility, unprojection weights, coverage and normals
do not change; only the warps do. Each iteration therefore reads the source images at three
fixed point sets, each moved by the fields:

* :class:`PairSamples`: the (view, vertex) pairs that can colour a vertex (the unprojection),
* :class:`ForegroundSamples`: the mesh's foreground pixels (the re-render and its target),
* :class:`BandSamples`: a band around the silhouettes (the alpha term; elsewhere the warped
  alpha and the mesh coverage are both constant).

Each holds, as ``image``, only the source channels it reads (``grid_sample``'s backward scales
with the channel count), and names them. Point lists are padded per view to (N, K, ...).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from ...render import default_renderer
from ...state import Mesh, Views
from ...unprojection import UnprojectionPlan
from .config import AppearanceConfig
from .field import FixedBilinear, grid_size

log = logging.getLogger(__name__)


@dataclass
class PairSamples:
    """(view, vertex) pairs with a nonzero unprojection weight, K1 per view (padded).

    image: (N, 4, h, w) source channels read: ``RGB``, ``FOREGROUND`` (eroded, 0/1).
    pos: (N, K1, 2) vertex positions (opt-res px); weight: (N, K1) unprojection weights, 0 on
    padding; vertex: (N*K1,) long vertex ids (0 on padding).
    """

    RGB = slice(0, 3)
    FOREGROUND = 3

    image: torch.Tensor
    pos: torch.Tensor
    weight: torch.Tensor
    vertex: torch.Tensor


@dataclass
class ForegroundSamples:
    """The mesh's foreground pixels, K2 per view (padded).

    image: (N, 4 or 7, h, w) source channels read: ``RGB``, ``ALPHA``, then ``NORMAL`` when the
    views carry normal maps. pos: (N, K2, 2) pixel centres (opt-res px); corners/bary:
    (N*K2, 3) vertex ids and barycentrics of the covering triangle (0 on padding); ok: (N, K2)
    bool, False on padding; mesh_normal: (N, K2, 3) the mesh's unit normals there, or None.
    """

    RGB = slice(0, 3)
    ALPHA = 3
    NORMAL = slice(4, 7)

    image: torch.Tensor
    pos: torch.Tensor
    corners: torch.Tensor
    bary: torch.Tensor
    ok: torch.Tensor
    mesh_normal: torch.Tensor | None


@dataclass
class BandSamples:
    """Pixels near a silhouette of the images or the mesh, K3 per view (padded).

    image: (N, 1, h, w) source channel read: ``ALPHA``. pos: (N, K3, 2) pixel centres (opt-res
    px); target: (N, K3) the mesh's antialiased coverage there; ok: (N, K3) 1.0, 0.0 on padding.
    """

    ALPHA = 0

    image: torch.Tensor
    pos: torch.Tensor
    target: torch.Tensor
    ok: torch.Tensor


def plan_settings(cfg: AppearanceConfig, erode_px: int) -> dict[str, Any]:
    """Keyword arguments of :meth:`UnprojectionPlan.build` from the settings."""
    return {"alpha_threshold": float(cfg.alpha_threshold), "erode_px": int(erode_px),
            "min_cos": float(cfg.min_cos), "cos_power": float(cfg.cos_power),
            "depth_tol": float(cfg.depth_tol), "mode": "blend"}


def _resize(x: torch.Tensor, res: tuple[int, int]) -> torch.Tensor:
    """(N, C, H, W) -> (N, C, h, w), antialiased when shrinking."""
    if tuple(x.shape[-2:]) == tuple(res):
        return x
    return F.interpolate(x, size=res, mode="bilinear", align_corners=False, antialias=True)


def _by_view(view: torch.Tensor, n: int) -> tuple[torch.Tensor, int]:
    """Rank of each point among those of its view (``view`` (K,) sorted ascending) and the
    largest per-view count: the layout of a padded (N, Kmax, ...) per-view point array."""
    counts = torch.bincount(view, minlength=n)
    start = torch.cumsum(counts, 0) - counts
    return torch.arange(view.numel(), device=view.device) - start[view], int(counts.max()) if view.numel() else 0


def _padded(view: torch.Tensor, rank: torch.Tensor, kmax: int, values: torch.Tensor, n: int, fill=0) -> torch.Tensor:
    """Scatter per-point ``values`` (K, ...) into a (N, kmax, ...) array filled with ``fill``."""
    out = torch.full((n, kmax, *values.shape[1:]), fill, dtype=values.dtype, device=values.device)
    out[view, rank] = values
    return out


def _sample(image: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of image (N, C, H, W) at grid (N, 1, K, 2) (normalised) -> (N, K, C)."""
    if grid.shape[2] == 0:
        return image.new_zeros(image.shape[0], 0, image.shape[1])
    return F.grid_sample(image, grid, mode="bilinear", padding_mode="border",
                         align_corners=False)[:, :, 0].permute(0, 2, 1)


@dataclass
class Samples:
    """The three point sets and the fixed maps from the fields to their sample positions.

    grid: G; size: (h, w) optimisation resolution; full_size: (H, W) of the views; denom:
    N*h*w, the normaliser of image-wide means; num_vertices: V; dtype: that of the mesh.
    Derived: sizes (K1, K2, K3); field_at_points, the :class:`FixedBilinear` of all points;
    image_grid (N, 1, K1+K2+K3, 2), their normalised image positions; to_norm (2,), full-res
    pixels to normalised units.
    """

    pairs: PairSamples
    foreground: ForegroundSamples
    band: BandSamples
    grid: int
    size: tuple[int, int]
    full_size: tuple[int, int]
    denom: float
    num_vertices: int
    dtype: torch.dtype

    def __post_init__(self) -> None:
        # all points in one field lookup; the fields are evaluated where the full-res dense_field
        # puts them (align_corners): full-res pixel centre (pos * s - 0.5) of (H, W) -> node
        # index (G - 1) / (H - 1) per pixel
        (oh, ow), (h, w), g = self.size, self.full_size, self.grid
        pos = torch.cat([self.pairs.pos, self.foreground.pos, self.band.pos], 1)  # (N, K, 2) opt px
        self.sizes = (self.pairs.pos.shape[1], self.foreground.pos.shape[1], self.band.pos.shape[1])
        pos_full = pos * (w / ow) - 0.5
        node_pos = torch.stack([pos_full[..., 0] * ((g - 1) / max(w - 1, 1)),
                                pos_full[..., 1] * ((g - 1) / max(h - 1, 1))], -1)
        self.field_at_points = FixedBilinear(node_pos, g)
        self.image_grid = torch.stack([2 * pos[..., 0] / ow - 1, 2 * pos[..., 1] / oh - 1], -1)[:, None]
        self.to_norm = torch.tensor([2.0 / w, 2.0 / h], dtype=self.dtype, device=pos.device)  # full-res px -> units

    @property
    def device(self) -> torch.device:
        return self.image_grid.device

    def lookup(self, fields: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The source images warped by ``fields`` (N, G, G, 2) at the three point sets:
        (N, K1, 4), (N, K2, 4 or 7), (N, K3, 1), channels as each set's ``image``."""
        d = self.field_at_points(fields * self.to_norm)                          # (N, K, 2) grid units
        g_pair, g_fg, g_band = torch.split(self.image_grid + d[:, None], self.sizes, 2)
        return (_sample(self.pairs.image, g_pair), _sample(self.foreground.image, g_fg),
                _sample(self.band.image, g_band))

    @classmethod
    @torch.no_grad()
    def build(cls, mesh: Mesh, views: Views, cfg: AppearanceConfig, renderer: Any = None) -> "Samples":
        """Rasterise the fixed ``mesh`` at the views' cameras (at most ``cfg.opt_res``) and
        collect the point sets. ``views`` on the mesh's device."""
        r = renderer if renderer is not None else default_renderer()
        images = views.images
        n, h, w, _ = images.shape
        opt = int(cfg.opt_res) or max(h, w)
        scale = min(1.0, opt / max(h, w))
        oh, ow = max(8, round(h * scale)), max(8, round(w * scale))
        s = w / ow  # full-res pixels per optimisation pixel
        cams = views.cameras.with_resolution((oh, ow))
        faces, verts = mesh.faces, mesh.vertices.detach()
        fixed = mesh.with_(vertices=verts)
        dt, device = verts.dtype, verts.device

        src = _resize(images.permute(0, 3, 1, 2).to(dt), (oh, ow))              # (N, 4, oh, ow) RGBA
        erode = max(1, round(int(cfg.erode_px) / s)) if int(cfg.erode_px) > 0 else 0
        fgmask = (src[:, 3:4] > float(cfg.alpha_threshold)).to(dt)
        if erode > 0:
            fgmask = -F.max_pool2d(-fgmask, 2 * erode + 1, stride=1, padding=erode)
        use_normals = float(cfg.w_normal) > 0 and views.normals is not None

        # one rasterisation of the fixed mesh: depth for visibility, coverage, normals
        clip = cams.to_clip(verts.to(cams.world_to_cam.dtype))
        rast = r.rasterize(clip, faces, (oh, ow))
        depth = r.interpolate(-cams.to_camera(verts)[..., 2:3], rast, faces)[..., 0]
        cover = r.antialias(rast.mask[..., None].to(dt), rast, clip, faces)[:, None, :, :, 0]  # (N, 1, oh, ow)
        plan = UnprojectionPlan.build(fixed, cams, r, depth=depth, **plan_settings(cfg, erode))

        px, _ = cams.project(verts)                                             # (N, V, 2)
        pk, pv = torch.nonzero(plan.weights > 0, as_tuple=True)
        rk, k1 = _by_view(pk, n)
        pairs = PairSamples(torch.cat([src[:, :3], fgmask], 1).contiguous(), _padded(pk, rk, k1, px[pk, pv], n),
                            _padded(pk, rk, k1, plan.weights[pk, pv], n), _padded(pk, rk, k1, pv, n).reshape(-1))

        fk, fy, fx = torch.nonzero(rast.mask, as_tuple=True)
        rf, k2 = _by_view(fk, n)
        corners = _padded(fk, rf, k2, faces[rast.tri_id[fk, fy, fx]], n)        # (N, K2, 3)
        bary = _padded(fk, rf, k2, rast.bary[fk, fy, fx].detach(), n)
        mesh_normal = None
        if use_normals:
            vn = fixed.vertex_normals()
            mesh_normal = F.normalize(torch.einsum("nkjc,nkj->nkc", vn[corners], bary), dim=-1, eps=1e-12)
            normals = _resize(views.normals.permute(0, 3, 1, 2).to(dt), (oh, ow))
        fg_image = torch.cat([src, normals], 1) if use_normals else src
        foreground = ForegroundSamples(
            fg_image.contiguous(), _padded(fk, rf, k2, torch.stack([fx, fy], -1).to(dt) + 0.5, n),
            corners.reshape(-1, 3).contiguous(), bary.reshape(-1, 3).contiguous(),
            _padded(fk, rf, k2, torch.ones_like(fk, dtype=torch.bool), n, False), mesh_normal)

        # a band around the silhouettes of both the images and the mesh
        band_r = max(1, math.ceil(float(cfg.band_px) / s))
        edge = torch.zeros(n, 1, oh, ow, dtype=torch.bool, device=device)
        for a in (src[:, 3:4], cover):
            edge |= (F.max_pool2d(a, 3, 1, 1) + F.max_pool2d(-a, 3, 1, 1)) > 1e-3
        near = F.max_pool2d(edge.to(dt), 2 * band_r + 1, 1, band_r)[:, 0] > 0
        bk, by, bx = torch.nonzero(near, as_tuple=True)
        rb, k3 = _by_view(bk, n)
        band = BandSamples(src[:, 3:4].contiguous(), _padded(bk, rb, k3, torch.stack([bx, by], -1).to(dt) + 0.5, n),
                           _padded(bk, rb, k3, cover[bk, 0, by, bx], n),
                           _padded(bk, rb, k3, torch.ones_like(bk, dtype=torch.bool), n, False).to(dt))
        g = grid_size(cfg, min(h, w))
        log.debug("appearance: grid %d, opt %dx%d, per view <= %d pairs, %d foreground, %d band points",
                  g, oh, ow, k1, k2, k3)
        return cls(pairs, foreground, band, g, (oh, ow), (h, w), float(n * oh * ow), mesh.num_vertices, dt)
