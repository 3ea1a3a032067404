"""The ``appearance`` enhancer (paper sec. 3.3): 2D deformation of the MV images, then unprojection.

One G x G x 2 offset grid ``F_k`` per MV image (pixel units of the full-resolution view),
upsampled bilinearly (align_corners=True) to a dense field ``d_k``; the warped image is
``I'_k(p) = I_k(p + d_k(p))`` (bilinear ``grid_sample``, border padding). Each iteration
unprojects the warped images onto the fixed mesh (:class:`fancy123.unprojection.UnprojectionPlan`),
re-renders the mesh at the MV cameras and minimises (Adam, keeping the best fields)::

    w_rgb MSE(rgb) + w_alpha MSE(alpha) + w_smooth smooth(F)          # the paper's loss
    + w_normal MSE(normals) + w_consensus consensus(F)                 # geometry anchors (ours)

``smooth = mean|F(i,j)-F(i+1,j)| + mean|F(i,j)-F(i,j+1)|``. The RGB term is taken on mesh
pixels whose three vertices some view colours (elsewhere the render has no unprojected colour);
it is normalised like an image-wide MSE. The alpha term compares the warped alpha with the
mesh's (fixed, antialiased) coverage, optionally both blurred (``alpha_blur_px``) so the
silhouette pulls from further inside.

Why the anchors: matching re-renders only makes the views agree with *each other*; a common
drift of the surface colours (a tangent displacement ``t`` of the surface, seen by every view
as ``J_k t``) costs nothing, so the consensus of independently misaligned views stays offset
from the truth (SPEC sec. 8). Terms that pin it to the geometry (measured effects in
``docs/results.md``):

* ``w_normal`` (on by default): when the views carry normal maps (warped like the images: they
  are predicted from, or generated with, the same images), MSE between the warped normal maps
  and the mesh's rendered normals: an absolute registration wherever the shape has detail.
* ``w_consensus`` (off; it hurt): per vertex seen by >= 2 views, the least-squares surface
  displacement ``t_v = argmin_t sum_k w_kv ||J_kv t - d_k(p_kv)||^2`` (``J_kv`` the 2x3 pixel
  Jacobian, ``t`` in the tangent plane) is the drift the fields agree on; its mean squared
  reprojection (px^2) is penalised. With 2-3 views per vertex the true correction's consensus
  is itself ~2 px, so the term fights the truth.
* ``alpha_blur_px``, ``robust_eps`` (Charbonnier), ``levels`` (coarse-to-fine), ``w_vertex``
  (vertex-space colour variance instead of / with the re-render): options, off by default.

Everything the fields do not change (rasterisation of the mesh, visibility, weights, the mesh
alpha and normals, the consensus coefficients) is computed once. The optimisation runs at
``opt_res`` (fields are in full-resolution pixels and scaled on use); the best fields then
warp the full-resolution images, which are unprojected for the final vertex colours.
``state.artifacts["mv_disagreement"]`` records how much the warped views still disagree.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from tqdm import tqdm

from ...cameras import Cameras
from ...components import StageContext, log
from ...state import InputError, Mesh, State, Views
from ...render import barycentric_mix
from ...sampling import FixedBilinear
from ...unprojection import UnprojectionPlan

DEFAULTS: dict[str, Any] = {
    # paper (SPEC sec. 4)
    "grid": 20,               # offset-grid nodes per side for a grid_ref_res view
    "grid_ref_res": 320,      # G scales with the view size below this (never above `grid`)
    "iterations": 100,
    "lr": 0.1,                # Adam, in full-resolution pixels
    "w_rgb": 1.0,
    "w_alpha": 1.0,
    "w_smooth": 0.001,
    "erode_px": 3,            # at full resolution; scaled at opt_res
    "alpha_threshold": 245 / 255,
    "min_cos": 0.05,
    "cos_power": 2.0,
    "depth_tol": 0.01,
    # ours
    "opt_res": 160,           # optimise at most at this size (0 = full resolution)
    "w_normal": 1.0,          # MSE(warped MV normals, mesh normals) when the views carry normal maps
    "w_consensus": 0.0,
    "w_vertex": 0.0,          # weighted variance of the views' colours at the vertices (no render)
    "alpha_blur_px": 0.0,     # Gaussian sigma (full-res px) on both alphas of the alpha term
    "robust_eps": 0.0,        # > 0: Charbonnier sqrt(r^2 + eps^2) - eps on the RGB residual
    "levels": 1,              # > 1: coarse-to-fine sum of grids G/2^l (same G-grid smoothness)
    "band_px": 16,            # alpha term on pixels this close (full-res px) to a silhouette
    "save_views": True,
    "cpu_threads": 1,         # torch threads for the loop on CPU (0 = leave as is); see enhance_appearance
    "keep_unseen": True,      # vertices no view colours keep the backbone's colour (else propagate)
}


def _params(cfg) -> dict[str, Any]:
    if cfg is None:
        return dict(DEFAULTS)
    get = cfg.get if hasattr(cfg, "get") else (lambda k, d: getattr(cfg, k, d))
    p = {k: get(k, v) for k, v in DEFAULTS.items()}
    for k, v in p.items():
        if v is None:
            p[k] = DEFAULTS[k]
    if int(p["grid"]) < 2:
        raise InputError(f"enhancers.appearance.grid must be >= 2, got {p['grid']}")
    if int(p["iterations"]) < 0:
        raise InputError(f"enhancers.appearance.iterations must be >= 0, got {p['iterations']}")
    if int(p["levels"]) < 1:
        raise InputError(f"enhancers.appearance.levels must be >= 1, got {p['levels']}")
    return p


def grid_size(p: dict[str, Any], res: int) -> int:
    """Nodes per side for a view of side ``res``: one node per ``grid_ref_res / grid`` px,
    at most ``grid`` (larger images are usually upsampled diffusion outputs whose misalignment
    is no finer than at the native size) and at least 4."""
    g = int(p["grid"])
    return max(2, min(g, max(4, round(g * res / float(p["grid_ref_res"])))))


# -- 2D deformation -----------------------------------------------------------------------------

def dense_field(fields: torch.Tensor, resolution: tuple[int, int]) -> torch.Tensor:
    """Bilinear (align_corners=True) upsampling of offset grids (N, G, G, 2) to (N, H, W, 2)."""
    return F.interpolate(fields.permute(0, 3, 1, 2), size=resolution, mode="bilinear",
                         align_corners=True).permute(0, 2, 3, 1)


def _pixel_grid(h: int, w: int, dtype, device) -> torch.Tensor:
    """(H, W, 2) normalised grid_sample coordinates (align_corners=False) of the pixel centres."""
    ys = (torch.arange(h, dtype=dtype, device=device) + 0.5) * (2.0 / h) - 1
    xs = (torch.arange(w, dtype=dtype, device=device) + 0.5) * (2.0 / w) - 1
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1)


def warp(images: torch.Tensor, fields: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """``I'(p) = I(p + d(p))``: images (N, C, H, W) warped by offset grids (N, G, G, 2) given in
    pixels of a view ``scale`` times larger (offsets are divided by ``scale``). Returns (N, C, H, W);
    differentiable w.r.t. both."""
    n, _, h, w = images.shape
    d = dense_field(fields, (h, w)) / scale
    base = _pixel_grid(h, w, images.dtype, images.device)
    grid = base[None] + d * torch.tensor([2.0 / w, 2.0 / h], dtype=images.dtype, device=images.device)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)


def smoothness(fields: torch.Tensor) -> torch.Tensor:
    """mean |F(i,j)-F(i+1,j)| + mean |F(i,j)-F(i,j+1)| of (N, G, G, 2) grids."""
    return (fields[:, 1:] - fields[:, :-1]).abs().mean() + (fields[:, :, 1:] - fields[:, :, :-1]).abs().mean()


def _gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (N, C, H, W), replicate padding."""
    if sigma <= 0:
        return x
    r = max(1, int(math.ceil(3 * sigma)))
    t = torch.arange(-r, r + 1, dtype=x.dtype, device=x.device)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    c = x.shape[1]
    x = F.conv2d(F.pad(x, (r, r, 0, 0), mode="replicate"), k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    return F.conv2d(F.pad(x, (0, 0, r, r), mode="replicate"), k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


# -- precomputed geometry -----------------------------------------------------------------------

def _resize(x: torch.Tensor, res: tuple[int, int]) -> torch.Tensor:
    """(N, C, H, W) -> (N, C, h, w), antialiased when shrinking."""
    if tuple(x.shape[-2:]) == tuple(res):
        return x
    return F.interpolate(x, size=res, mode="bilinear", align_corners=False, antialias=True)


def pixel_jacobians(cameras: Cameras, points: torch.Tensor, step: float = 1e-3) -> torch.Tensor:
    """d(pixel)/d(world) of every point in every view, (N, P, 2, 3), by central differences.

    points: (P, 3). Pixels of ``cameras.resolution``."""
    cols = []
    for i in range(3):
        e = torch.zeros(3, dtype=points.dtype, device=points.device)
        e[i] = step
        cols.append((cameras.project(points + e)[0] - cameras.project(points - e)[0]) / (2 * step))
    return torch.stack(cols, -1)


@dataclass
class ConsensusOperator:
    """Linear map from per-view offsets at the vertices to the reprojected consensus drift.

    For vertex v seen by >= 2 views: ``t_v = sum_k K_kv f_kv`` (least-squares tangent drift of
    the offsets ``f_kv`` (px) the views apply at the vertex), penalty
    ``sum_k w_kv ||J_kv t_v||^2 / sum_k w_kv`` averaged over those vertices.

    Attributes (M multi-view vertices, N views):
        index: (M,) vertex ids; grid: (N, 1, M, 2) align_corners=True sample positions in the
        offset grids; gain: (N, M, 3, 2) ``K_kv``; jac: (N, M, 2, 3); weight: (N, M) normalised.
    """

    index: torch.Tensor
    grid: torch.Tensor
    gain: torch.Tensor
    jac: torch.Tensor
    weight: torch.Tensor

    @classmethod
    def build(cls, mesh: Mesh, cameras: Cameras, weights: torch.Tensor, normal_stiffness: float = 1e3
              ) -> "ConsensusOperator | None":
        """cameras at full resolution; weights (N, V) from the plan (after the alpha test)."""
        multi = (weights > 0).sum(0) >= 2
        if not bool(multi.any()):
            return None
        idx = torch.nonzero(multi).squeeze(1)
        verts = mesh.vertices.detach()[idx]
        nrm = mesh.vertex_normals().detach()[idx]
        w = weights[:, idx]
        w = w / w.sum(0, keepdim=True)
        jac = pixel_jacobians(cameras, verts)                              # (N, M, 2, 3)
        a = torch.einsum("nm,nmij,nmik->mjk", w, jac, jac)                 # (M, 3, 3)
        # forbid drift along the normal (the colours slide on the surface); scale to the data
        stiff = normal_stiffness * a.diagonal(dim1=-2, dim2=-1).sum(-1).clamp_min(1e-12)
        a = a + stiff[:, None, None] * nrm[:, :, None] * nrm[:, None, :]
        a = a + 1e-9 * stiff[:, None, None] * torch.eye(3, dtype=a.dtype, device=a.device)
        gain = torch.einsum("mjk,nmlk,nm->nmjl", torch.linalg.inv(a), jac, w)  # (N, M, 3, 2)
        h, wd = cameras.resolution
        px, _ = cameras.project(verts)                                     # (N, M, 2)
        # pixel centre i <-> dense-field row i <-> grid coordinate i (G-1)/(H-1) (align_corners)
        gx = 2 * (px[..., 0] - 0.5) / max(wd - 1, 1) - 1
        gy = 2 * (px[..., 1] - 0.5) / max(h - 1, 1) - 1
        grid = torch.stack([gx, gy], -1).clamp(-1, 1)[:, None]
        return cls(idx, grid, gain, jac, w)

    def penalty(self, fields: torch.Tensor) -> torch.Tensor:
        """Mean squared reprojected consensus drift (px^2) of offset grids (N, G, G, 2)."""
        f = F.grid_sample(fields.permute(0, 3, 1, 2), self.grid.to(fields), mode="bilinear",
                          padding_mode="border", align_corners=True)[:, :, 0].permute(0, 2, 1)  # (N, M, 2)
        t = torch.einsum("nmjl,nml->mj", self.gain, f)                                          # (M, 3)
        r = torch.einsum("nmij,mj->nmi", self.jac, t)                                           # (N, M, 2)
        return (self.weight * r.square().sum(-1)).sum(0).mean()


# -- the optimisation ---------------------------------------------------------------------------

@dataclass
class AppearanceResult:
    """Outcome of :func:`optimize_fields`.

    Attributes:
        fields: (N, G, G, 2) best offset grids, pixels of the full-resolution views.
        warped: (N, H, W, 4) full-resolution images warped by ``fields``.
        losses: total loss per iteration; best_iteration: index of the kept fields.
        terms: the loss terms (floats) at the kept fields.
    """

    fields: torch.Tensor
    warped: torch.Tensor
    losses: list[float] = field(default_factory=list)
    best_iteration: int = -1
    terms: dict[str, float] = field(default_factory=dict)


def _plan_params(p: dict[str, Any], erode_px: int) -> dict[str, Any]:
    return {"alpha_threshold": float(p["alpha_threshold"]), "erode_px": int(erode_px),
            "min_cos": float(p["min_cos"]), "cos_power": float(p["cos_power"]),
            "depth_tol": float(p["depth_tol"]), "mode": "blend"}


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


def _sample(table: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of table (N, C, H, W) at grid (N, 1, K, 2) (normalised) -> (N, K, C)."""
    if grid.shape[2] == 0:
        return table.new_zeros(table.shape[0], 0, table.shape[1])
    return F.grid_sample(table, grid, mode="bilinear", padding_mode="border",
                         align_corners=False)[:, :, 0].permute(0, 2, 1)


def optimize_fields(mesh: Mesh, views: Views, params: dict[str, Any] | None = None, renderer: Any = None,
                    progress: bool = False) -> AppearanceResult:
    """Optimise one offset grid per view (see the module docstring); returns the best fields and
    the full-resolution warped images. ``params``: keys of ``DEFAULTS`` (missing ones default).

    Per iteration only three fixed point sets are looked up (one ``grid_sample`` of the fields
    and one of the source images, per view, at padded point lists): the (view, vertex) pairs
    that can colour a vertex (the unprojection), the mesh's foreground pixels (the re-render
    and its target, the warped image there) and a band around the silhouettes (the alpha term;
    elsewhere warped alpha and coverage are both constant). The re-render of the fixed mesh is
    the barycentric mix of vertex colours of one rasterisation made before the loop."""
    from ...render import default_renderer

    p = {**DEFAULTS, **(params or {})}
    r = renderer if renderer is not None else default_renderer()
    device = mesh.device
    images = views.images.to(device)
    n, h, w, _ = images.shape
    cams = views.cameras.to(device)
    g = grid_size(p, min(h, w))
    opt = int(p["opt_res"]) or max(h, w)
    scale = min(1.0, opt / max(h, w))
    oh, ow = max(8, round(h * scale)), max(8, round(w * scale))
    s = w / ow  # full-res pixels per optimisation pixel
    ocams = cams.with_resolution((oh, ow))
    faces = mesh.faces
    verts = mesh.vertices.detach()
    fixed = mesh.with_(vertices=verts)
    dt = verts.dtype

    with torch.no_grad():
        # source channels at opt res: RGB, alpha, alpha for the alpha term, eroded foreground, normals
        src = images.permute(0, 3, 1, 2).to(dt)
        sig = float(p["alpha_blur_px"]) / s
        src_o = _resize(src, (oh, ow))
        erode_o = max(1, round(int(p["erode_px"]) / s)) if int(p["erode_px"]) > 0 else 0
        fgmask = (src_o[:, 3:4] > float(p["alpha_threshold"])).to(dt)
        if erode_o > 0:
            fgmask = -F.max_pool2d(-fgmask, 2 * erode_o + 1, stride=1, padding=erode_o)
        chans = [src_o, _gaussian_blur(src_o[:, 3:4], sig) if sig > 0 else src_o[:, 3:4], fgmask]
        use_normals = float(p["w_normal"]) > 0 and views.normals is not None
        if use_normals:
            chans.append(_resize(views.normals.to(device).permute(0, 3, 1, 2).to(dt), (oh, ow)))
        table = torch.cat(chans, 1).contiguous()                             # (N, C, oh, ow)
        C_ALPHA, C_FG, C_N = 4, 5, 6

        # one rasterisation of the fixed mesh: depth for visibility, coverage, normals
        clip = ocams.to_clip(verts.to(ocams.world_to_cam.dtype))
        rast = r.rasterize(clip, faces, (oh, ow))
        depth_img = r.interpolate(-ocams.to_camera(verts)[..., 2:3], rast, faces)[..., 0]
        cover = r.antialias(rast.mask[..., None].to(dt), rast, clip, faces)[:, None, :, :, 0]  # (N,1,oh,ow)
        cover_l = _gaussian_blur(cover, sig) if sig > 0 else cover
        plan = UnprojectionPlan.build(fixed, ocams, r, depth=depth_img, **_plan_params(p, erode_o))

        # point set 1: (view, vertex) pairs that can colour a vertex
        px_o, _ = ocams.project(verts)                                       # (N, V, 2)
        pk, pv = torch.nonzero(plan.weights > 0, as_tuple=True)
        rk, k1 = _by_view(pk, n)
        pair_pos = _padded(pk, rk, k1, px_o[pk, pv], n)
        pair_w = _padded(pk, rk, k1, plan.weights[pk, pv], n)                 # 0 on padding
        pair_v = _padded(pk, rk, k1, pv, n).reshape(-1)
        # point set 2: the mesh's foreground pixels
        fk, fy, fx = torch.nonzero(rast.mask, as_tuple=True)
        rf, k2 = _by_view(fk, n)
        fg_pos = _padded(fk, rf, k2, torch.stack([fx, fy], -1).to(dt) + 0.5, n)
        vidx = _padded(fk, rf, k2, faces[rast.tri_id[fk, fy, fx]], n)       # (N, K2, 3)
        bary = _padded(fk, rf, k2, rast.bary[fk, fy, fx].detach(), n)       # 0 on padding
        fg_ok = _padded(fk, rf, k2, torch.ones_like(fk, dtype=torch.bool), n, False)
        vidx_flat = vidx.reshape(-1)
        vidx_rows = vidx.reshape(-1, 3).contiguous()   # (N*K2, 3) for the fused interpolation
        bary_rows = bary.reshape(-1, 3).contiguous()
        mesh_n = None
        if use_normals:
            vn = fixed.vertex_normals()
            mesh_n = F.normalize(torch.einsum("nkjc,nkj->nkc", vn[vidx], bary), dim=-1, eps=1e-12)
        # point set 3: a band around the silhouettes of both the images and the mesh
        band_r = max(1, math.ceil((float(p["band_px"]) + 3 * float(p["alpha_blur_px"])) / s))
        edge = torch.zeros(n, 1, oh, ow, dtype=torch.bool, device=device)
        for a in (src_o[:, 3:4], cover, table[:, C_ALPHA:C_ALPHA + 1], cover_l):
            edge |= (F.max_pool2d(a, 3, 1, 1) + F.max_pool2d(-a, 3, 1, 1)) > 1e-3
        band = F.max_pool2d(edge.to(dt), 2 * band_r + 1, 1, band_r)[:, 0] > 0
        bk, by, bx = torch.nonzero(band, as_tuple=True)
        rb, k3 = _by_view(bk, n)
        band_pos = _padded(bk, rb, k3, torch.stack([bx, by], -1).to(dt) + 0.5, n)
        band_target = _padded(bk, rb, k3, cover_l[bk, 0, by, bx], n)
        band_ok = _padded(bk, rb, k3, torch.ones_like(bk, dtype=torch.bool), n, False).to(dt)

        # each point set samples only the channels it uses (the grid_sample backward scales with them)
        t_pair = table[:, [0, 1, 2, C_FG]].contiguous()                          # RGB, eroded fg
        t_fg = table[:, [0, 1, 2, 3] + ([C_N, C_N + 1, C_N + 2] if use_normals else [])].contiguous()
        t_band = table[:, [C_ALPHA]].contiguous()                                # alpha of the alpha term
        pos = torch.cat([pair_pos, fg_pos, band_pos], 1)                      # (N, K, 2) opt px
        sizes = (k1, k2, k3)
        # the fields are evaluated where full-res dense_field puts these points (align_corners):
        # full-res pixel centre (pos * s - 0.5) of (h, w) -> node index (G - 1) / (h - 1) per pixel
        pos_full = pos * s - 0.5
        node_pos = torch.stack([pos_full[..., 0] * ((g - 1) / max(w - 1, 1)),
                                pos_full[..., 1] * ((g - 1) / max(h - 1, 1))], -1)
        field_at_points = FixedBilinear(node_pos, g)
        image_grid = torch.stack([2 * pos[..., 0] / ow - 1, 2 * pos[..., 1] / oh - 1], -1)[:, None]
        to_norm = torch.tensor([2.0 / w, 2.0 / h], dtype=dt, device=device)  # full-res px -> grid units
        cons = None
        if float(p["w_consensus"]) > 0:
            cons = ConsensusOperator.build(fixed, cams, plan.view_weights(src_o.permute(0, 2, 3, 1)))
        denom = float(n * oh * ow)
        nv = mesh.num_vertices
        log.debug("appearance: grid %d, opt %dx%d, per view <= %d pairs, %d foreground, %d band points",
                  g, oh, ow, k1, k2, k3)

    levels = int(p["levels"])
    gsizes = [max(2, round(g / 2 ** (levels - 1 - i))) for i in range(levels)]
    leaves = [torch.zeros(n, gs, gs, 2, dtype=dt, device=device, requires_grad=True) for gs in gsizes]

    def compose() -> torch.Tensor:
        out = leaves[-1]
        for q in leaves[:-1]:
            out = out + dense_field(q, (g, g))
        return out

    optim = torch.optim.Adam(leaves, lr=float(p["lr"]))
    best = (math.inf, -1, torch.zeros(n, g, g, 2, dtype=dt, device=device), {})
    losses: list[float] = []
    eps = float(p["robust_eps"])
    iters = int(p["iterations"])
    for it in tqdm(range(iters + 1), desc="appearance", disable=not progress, leave=False):
        fields = compose()
        d = field_at_points(fields * to_norm)                                     # (N, K, 2) grid units
        g_pair, g_fg, g_band = torch.split(image_grid + d[:, None], sizes, 2)
        v_pair, v_fg, v_band = _sample(t_pair, g_pair), _sample(t_fg, g_fg), _sample(t_band, g_band)
        # unprojection of the warped images (the foreground test follows the warps)
        wgt = (pair_w * (v_pair[..., 3].detach() > 0.999).to(dt)).reshape(-1)
        wsum = torch.zeros(nv, dtype=dt, device=device).index_add_(0, pair_v, wgt)
        colors = torch.zeros(nv, 3, dtype=dt, device=device).index_add(
            0, pair_v, wgt[:, None] * v_pair[..., :3].reshape(-1, 3))
        colors = colors / wsum.clamp_min(1e-12)[:, None]
        # re-render at the mesh's foreground pixels, where all three corners got a colour
        rendered = barycentric_mix(colors, vidx_rows, bary_rows).view(*vidx.shape[:2], 3)
        known = ((wsum > 0).to(dt).index_select(0, vidx_flat).view(vidx.shape).amin(-1) * fg_ok)
        res2 = (rendered - v_fg[..., :3]).square().sum(-1)
        if eps > 0:
            res2 = 2 * eps * ((res2 + eps ** 2).sqrt() - eps)  # Charbonnier: ~r^2 below eps, linear above
        terms = {"rgb": (known * res2).sum() / (3 * denom),
                 "alpha": (band_ok * (v_band[..., 0] - band_target).square()).sum() / denom,
                 "smooth": smoothness(fields)}
        loss = p["w_rgb"] * terms["rgb"] + p["w_alpha"] * terms["alpha"] + p["w_smooth"] * terms["smooth"]
        if mesh_n is not None:
            fgn = ((v_fg[..., 3].detach() > 0.5) & fg_ok).to(dt)
            terms["normal"] = (fgn * (v_fg[..., 4:7] - mesh_n).square().sum(-1)).sum() / (3 * denom)
            loss = loss + p["w_normal"] * terms["normal"]
        if float(p["w_vertex"]) > 0:
            dev = (v_pair[..., :3].reshape(-1, 3) - colors.index_select(0, pair_v)).square().sum(-1)
            terms["vertex"] = (wgt * dev).sum() / (3 * wgt.sum().clamp_min(1e-12))
            loss = loss + p["w_vertex"] * terms["vertex"]
        if cons is not None:
            terms["consensus"] = cons.penalty(fields)
            loss = loss + p["w_consensus"] * terms["consensus"]
        lv = float(loss.detach())
        losses.append(lv)
        if lv < best[0]:
            best = (lv, it, fields.detach().clone(), {k: float(v.detach()) for k, v in terms.items()})
        if it == iters:
            break
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()

    fields = best[2]
    with torch.no_grad():
        warped_full = warp(images.permute(0, 3, 1, 2), fields, 1.0).permute(0, 2, 3, 1).clamp(0, 1)
    return AppearanceResult(fields, warped_full, losses, best[1], best[3])


def _save_views(images: torch.Tensor, convention: str, path) -> None:
    """The warped views as one grid image, laid out as the backbone does (else one row)."""
    from ...conventions import get_convention
    from ...io.images import merge_grid, save_image

    n = images.shape[0]
    rows, cols = 1, n
    try:
        layout = get_convention(convention).grid
        if layout is not None and layout[0] * layout[1] == n:
            rows, cols = layout
    except Exception:  # an unknown convention only changes the layout of a diagnostic image
        pass
    save_image(merge_grid(images.detach().cpu(), rows, cols), path)


def enhance_appearance(mesh: Mesh, views: Views, params: dict[str, Any] | None = None, renderer: Any = None,
                       progress: bool = False) -> tuple[Mesh, AppearanceResult, float]:
    """Optimise the fields, then unproject the full-resolution warped images onto ``mesh``.

    Returns (the mesh with new vertex colours, the optimisation result, ``mv_disagreement`` of
    the warped views)."""
    p = {**DEFAULTS, **(params or {})}
    views = views.to(mesh.device)
    # Each iteration is many small tensor ops, where intra-op threads give little and cost sync:
    # on the 2-core dev VM, 1 thread took 5.0-7.8 s and 2 threads 6.2-7.4 s (median of 5 objects,
    # runs varying with the VM's steal time); the evaluation runs used 1 thread as well.
    threads = torch.get_num_threads()
    if mesh.device.type == "cpu" and int(p["cpu_threads"]) > 0:
        torch.set_num_threads(int(p["cpu_threads"]))
    try:
        result = optimize_fields(mesh, views, p, renderer, progress=progress)
    finally:
        torch.set_num_threads(threads)
    keep = bool(p["keep_unseen"]) and mesh.vertex_colors is not None
    with torch.no_grad():
        plan = UnprojectionPlan.build(mesh, views.cameras, renderer,
                                      **{**_plan_params(p, int(p["erode_px"])), "mode": "overwrite" if keep else "blend"})
        colors = plan.colors(result.warped, mesh.vertex_colors if keep else None).clamp(0, 1)
        disagreement = plan.disagreement(result.warped)
    return mesh.with_(vertex_colors=colors), result, disagreement


def appearance_enhancer(state: State, cfg, ctx: StageContext) -> State:
    """Warp the MV images into agreement, then colour the mesh by unprojecting them.

    Raises InputError when the state has no multiview images."""
    if state.views is None or len(state.views) == 0:
        raise InputError("enhancer 'appearance' needs multiview images, but this backbone gave none "
                         f"(convention {state.convention!r}); drop it from enhancers=[...] "
                         "(backbones without MV views get geometry and fidelity only)")
    p = _params(cfg)
    mesh, result, disagreement = enhance_appearance(state.mesh, state.views, p, ctx.renderer, ctx.progress)
    mag = float(dense_field(result.fields, tuple(state.views.images.shape[1:3])).norm(dim=-1).square().mean().sqrt())
    log.info("appearance: %d views, grid %d, best iteration %d, loss %.3g -> %.3g, field RMS %.2f px, "
             "mv_disagreement %.4f", len(state.views), result.fields.shape[1], result.best_iteration,
             result.losses[0] if result.losses else math.nan, min(result.losses, default=math.nan), mag,
             disagreement)
    state.mesh = mesh
    state.artifacts["mv_disagreement"] = disagreement
    state.artifacts["appearance_field_rms_px"] = mag
    path = ctx.stage_path("appearance", "_views.png") if p["save_views"] else None
    if path is not None:
        _save_views(result.warped, state.convention, path)
    return state
