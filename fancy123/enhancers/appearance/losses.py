"""The loss of the appearance optimisation, term by term::

    w_rgb rgb + w_alpha alpha + w_smooth smooth        # the paper's loss
    + w_normal normal                                  # ours: anchors the views to the geometry

Each iteration unprojects the warped images onto the fixed mesh (vertex colours: the weighted
mean over the (view, vertex) pairs whose warped foreground test passes) and re-renders them at
the mesh's foreground pixels (the barycentric mix of one rasterisation made before the loop).
Means are normalised like image-wide means (over N*h*w pixels, and 3 channels for colours).
"""
from __future__ import annotations

import torch

from ...render import barycentric_mix
from .config import AppearanceConfig
from .field import smoothness as smooth
from .samples import BandSamples, ForegroundSamples, PairSamples, Samples

__all__ = ["alpha", "normal", "rgb", "smooth", "terms", "total", "vertex_colors"]


def vertex_colors(pairs: PairSamples, values: torch.Tensor, num_vertices: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Unprojection of the warped images: values (N, K1, 4) read at ``pairs`` -> colours (V, 3)
    and their weight sums (V,) (0: no view colours the vertex). Only the colours carry gradient
    (the foreground test follows the warps)."""
    wgt = (pairs.weight * (values[..., pairs.FOREGROUND].detach() > 0.999).to(pairs.weight.dtype)).reshape(-1)
    wsum = torch.zeros(num_vertices, dtype=wgt.dtype, device=wgt.device).index_add_(0, pairs.vertex, wgt)
    colors = torch.zeros(num_vertices, 3, dtype=wgt.dtype, device=wgt.device).index_add(
        0, pairs.vertex, wgt[:, None] * values[..., pairs.RGB].reshape(-1, 3))
    return colors / wsum.clamp_min(1e-12)[:, None], wsum


def rgb(fg: ForegroundSamples, values: torch.Tensor, colors: torch.Tensor, wsum: torch.Tensor,
        denom: float) -> torch.Tensor:
    """MSE between the re-render of ``colors`` (V, 3) and the warped images, values (N, K2, C)
    read at ``fg``, on pixels whose three corners some view colours (``wsum`` (V,) > 0; elsewhere
    the render has no unprojected colour). A scalar."""
    n, k = values.shape[:2]
    rendered = barycentric_mix(colors, fg.corners, fg.bary).view(n, k, 3)
    known = (wsum > 0).to(colors.dtype).index_select(0, fg.corners.reshape(-1)).view(n, k, 3).amin(-1) * fg.ok
    return (known * (rendered - values[..., fg.RGB]).square().sum(-1)).sum() / (3 * denom)


def alpha(band: BandSamples, values: torch.Tensor, denom: float) -> torch.Tensor:
    """MSE between the warped alpha, values (N, K3, 1) read at ``band``, and the mesh's coverage.
    A scalar."""
    return (band.ok * (values[..., band.ALPHA] - band.target).square()).sum() / denom


def normal(fg: ForegroundSamples, values: torch.Tensor, denom: float) -> torch.Tensor:
    """MSE between the warped normal maps, values (N, K2, 7) read at ``fg``, and the mesh's
    normals, on the warped images' foreground (alpha > 0.5). A scalar."""
    inside = ((values[..., fg.ALPHA].detach() > 0.5) & fg.ok).to(values.dtype)
    return (inside * (values[..., fg.NORMAL] - fg.mesh_normal).square().sum(-1)).sum() / (3 * denom)


def terms(samples: Samples, fields: torch.Tensor) -> dict[str, torch.Tensor]:
    """Every term at offset grids ``fields`` (N, G, G, 2): ``rgb``, ``alpha``, ``smooth`` and,
    when the views carry normal maps (and ``w_normal`` > 0), ``normal``."""
    v_pair, v_fg, v_band = samples.lookup(fields)
    colors, wsum = vertex_colors(samples.pairs, v_pair, samples.num_vertices)
    out = {"rgb": rgb(samples.foreground, v_fg, colors, wsum, samples.denom),
           "alpha": alpha(samples.band, v_band, samples.denom),
           "smooth": smooth(fields)}
    if samples.foreground.mesh_normal is not None:
        out["normal"] = normal(samples.foreground, v_fg, samples.denom)
    return out


def total(values: dict[str, torch.Tensor], cfg: AppearanceConfig) -> torch.Tensor:
    """The weighted sum of :func:`terms`."""
    loss = cfg.w_rgb * values["rgb"] + cfg.w_alpha * values["alpha"] + cfg.w_smooth * values["smooth"]
    if "normal" in values:
        loss = loss + cfg.w_normal * values["normal"]
    return loss
