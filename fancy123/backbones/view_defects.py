"""Seeded simulations of what MV diffusion (and the normal ControlNet after it) does to views.

Every random field here is a sum of random Fourier modes (random wave vector, phase and
amplitude), evaluated at the pixel centres. That family is stationary and isotropic, has no
lattice and no preferred axes, and is defined independently of the image resolution (the same
draws give the same field at any tile size). It is deliberately not the form of the appearance
enhancer's correction (offsets on a regular grid, bilinearly upsampled): a grid represents a
smooth random field only approximately, and a field whose wavelength is under two grid cells
not at all.

* :func:`random_fourier_field`: the field generator (band-limited or Gaussian-correlated);
* :func:`warp_fields` / :func:`compose_warps` / :func:`warp_images`: MV misalignment;
* :func:`perturb_normals`: spatially smooth angular noise of normal maps;
* :func:`color_jitter` / :func:`perturb_detail`: per-view photometric inconsistency;
* :func:`quantize_8bit`: what writing the grid as a PNG does.

Amplitudes in pixels are pixels of the tile at hand; spatial scales are fractions of the tile
side. Each function takes its own ``numpy.random.Generator`` so that defects draw from
independent streams.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

# Wave numbers (cycles per tile side) of the smooth misalignment: from a near-global shift
# (half a cycle) to local bends about a third of the view wide.
SMOOTH_CYCLES = (0.5, 2.5)
# Relative width of the fine field's band around its centre frequency.
FINE_BAND = 0.25
# Modes per random field: enough for a Gaussian-looking field, cheap (separable sums).
MODES = 48


def random_fourier_field(rng: np.random.Generator, n: int, channels: int, res: tuple[int, int],
                         cycles: tuple[float, float] | None = None, corr_len: float | None = None,
                         modes: int = MODES) -> torch.Tensor:
    """``n`` independent zero-mean random fields, (n, H, W, channels) float32, unscaled.

    ``f_c(p) = sum_m a_mc cos(2 pi k_m . p + phi_m)`` with ``p`` the pixel centre in units of
    the tile side, phases uniform and amplitudes ``a_mc`` standard normal. Wave vectors have
    uniform directions and either a length uniform in ``cycles = (lo, hi)`` (cycles per side;
    a band-limited field) or, with ``corr_len`` (fraction of the side), a 2D normal
    distribution of std ``1 / (2 pi corr_len)``: the spectrum of a field whose correlation
    falls as ``exp(-r^2 / (2 corr_len^2))`` (random Fourier features). Exactly one of the two.
    The draws do not depend on ``res``."""
    if (cycles is None) == (corr_len is None):
        raise ValueError("give exactly one of cycles and corr_len")
    if cycles is not None:
        lo, hi = cycles
        length = rng.uniform(lo, hi, size=(n, modes))
        angle = rng.uniform(0.0, 2 * math.pi, size=(n, modes))
        k = np.stack([length * np.cos(angle), length * np.sin(angle)], -1)
    else:
        k = rng.standard_normal((n, modes, 2)) / (2 * math.pi * corr_len)
    phase = rng.uniform(0.0, 2 * math.pi, size=(n, modes))
    amp = rng.standard_normal((n, modes, channels)) / math.sqrt(modes / 2)
    h, w = res
    xs = (np.arange(w) + 0.5) / w
    ys = (np.arange(h) + 0.5) / h
    # cos(a + b) = cos a cos b - sin a sin b separates x from y: one (H C, 2M) @ (2M, W)
    # matrix product per field
    ax = 2 * math.pi * k[..., 0, None] * xs  # (n, M, W)
    ay = 2 * math.pi * k[..., 1, None] * ys + phase[..., None]  # (n, M, H)
    left = np.concatenate([np.cos(ay)[..., None] * amp[:, :, None], -np.sin(ay)[..., None] * amp[:, :, None]], 1)
    right = np.concatenate([np.cos(ax), np.sin(ax)], 1)  # (n, 2M, W)
    left = torch.from_numpy(left.transpose(0, 2, 3, 1).reshape(n, h * channels, 2 * modes)).float()
    out = torch.bmm(left, torch.from_numpy(right).float())  # (n, H C, W)
    return out.view(n, h, channels, w).permute(0, 1, 3, 2).contiguous()


def _scale_to_rms(fields: torch.Tensor, rms: float) -> torch.Tensor:
    """Scale each of the (n, H, W, C) fields so its RMS vector length over the tile is ``rms``."""
    cur = fields.square().sum(-1).mean((1, 2)).sqrt().clamp_min(1e-12)
    return fields * (rms / cur)[:, None, None, None]


def warp_fields(rng: np.random.Generator, n: int, res: tuple[int, int], rms_px: float,
                cycles: tuple[float, float]) -> torch.Tensor:
    """``n`` random displacement fields in pixels, (n, H, W, 2) float32 as (dx, dy), wave
    numbers in ``cycles`` (per tile side), each scaled to an RMS length of exactly ``rms_px``
    over the tile. 0 gives zeros and draws nothing."""
    if rms_px <= 0:
        return torch.zeros(n, *res, 2)
    return _scale_to_rms(random_fourier_field(rng, n, 2, res, cycles=cycles), rms_px)


def fine_cycles(center: float) -> tuple[float, float]:
    """The band (cycles per side) of the fine misalignment around ``center`` cycles."""
    return (center * (1 - FINE_BAND), center * (1 + FINE_BAND))


def compose_warps(first: torch.Tensor, then: torch.Tensor) -> torch.Tensor:
    """The single field of warping by ``first`` and then by ``then`` (both (N, H, W, 2) px):
    ``warp(warp(I, first), then)(p) = I(p + then(p) + first(p + then(p)))``, so an image is
    resampled once. Returns (N, H, W, 2)."""
    return then + warp_images(first, then)


def warp_images(images: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """``I'(p) = I(p + d(p))`` by bilinear ``grid_sample`` with border padding.

    images: (N, H, W, C); disp: (N, H, W, 2) pixels (dx = columns, dy = rows). Returns (N, H, W, C)."""
    n, h, w, _ = images.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=images.dtype, device=images.device) + 0.5,
                            torch.arange(w, dtype=images.dtype, device=images.device) + 0.5, indexing="ij")
    d = disp.to(images)
    grid = torch.stack([2 * (xs + d[..., 0]) / w - 1, 2 * (ys + d[..., 1]) / h - 1], -1)
    out = F.grid_sample(images.permute(0, 3, 1, 2), grid, mode="bilinear", padding_mode="border",
                        align_corners=False)
    return out.permute(0, 2, 3, 1)


# -- normal maps --------------------------------------------------------------------------------

def perturb_normals(rng: np.random.Generator, normals: torch.Tensor, rms_deg: float,
                    corr_len: float) -> torch.Tensor:
    """Tilt unit normals by a spatially smooth random angle.

    A Gaussian-correlated random 3-vector field (correlation length ``corr_len`` of the side)
    is projected onto each normal's tangent plane and scaled per view so that the tilt angle
    ``atan(|t|)`` has an RMS of ``rms_deg`` over the foreground; ``n' = normalize(n + t)``.
    Per-pixel noise would average away in any loss; smooth noise biases whole regions, as
    predicted normals do. Background (zero) normals stay zero; 0 returns the input.

    normals: (N, H, W, 3), unit on the foreground, zero elsewhere. Returns (N, H, W, 3)."""
    if rms_deg <= 0:
        return normals
    n, h, w, _ = normals.shape
    noise = random_fourier_field(rng, n, 3, (h, w), corr_len=corr_len).to(normals)
    fg = normals.square().sum(-1, keepdim=True) > 0.25
    tangent = (noise - (noise * normals).sum(-1, keepdim=True) * normals) * fg
    # |t| is the tangent of the tilt; at a few degrees atan is linear to well under 1 %
    mean_sq = tangent.square().sum((1, 2, 3)) / fg.sum((1, 2, 3)).clamp_min(1)
    tangent = tangent * (math.tan(math.radians(rms_deg)) / mean_sq.sqrt().clamp_min(1e-12))[:, None, None, None]
    out = normals + tangent
    return out * torch.rsqrt(out.square().sum(-1, keepdim=True).clamp_min(1e-24)) * fg


# -- photometric inconsistency --------------------------------------------------------------------

def color_jitter(rng: np.random.Generator, premul: torch.Tensor, alpha: torch.Tensor, sigma: float) -> torch.Tensor:
    """Per-view gain, offset and white balance of the object's colour.

    Each view k gets ``c' = g_k * w_k * c + o_k`` on its straight colour ``c``, with a gain
    ``g ~ N(1, sigma)``, an offset ``o ~ N(0, sigma)`` and per-channel white-balance factors
    ``w ~ N(1, sigma)`` normalised to mean 1; the result is clamped to [0, 1]. 0 returns the input.

    premul: (N, H, W, 3) colour premultiplied by alpha; alpha: (N, H, W, 1) coverage.
    Returns (N, H, W, 3) premultiplied."""
    if sigma <= 0:
        return premul
    n = premul.shape[0]
    gain = 1 + sigma * rng.standard_normal(n)
    offset = sigma * rng.standard_normal(n)
    white = 1 + sigma * rng.standard_normal((n, 3))
    white = white / white.mean(1, keepdims=True)
    scale = torch.from_numpy(gain[:, None] * white).to(premul)[:, None, None, :]
    shift = torch.from_numpy(offset).to(premul)[:, None, None, None]
    return torch.minimum((scale * premul + shift * alpha).clamp_min(0), alpha)


def _gaussian_blur(images: torch.Tensor, sigma_px: float) -> torch.Tensor:
    """Separable Gaussian blur of (N, H, W, C) with reflect padding."""
    r = max(1, math.ceil(3 * sigma_px))
    x = torch.arange(-r, r + 1, dtype=images.dtype, device=images.device)
    k = torch.exp(-0.5 * (x / sigma_px) ** 2)
    k = k / k.sum()
    c = images.shape[-1]
    t = images.permute(0, 3, 1, 2)
    t = F.conv2d(F.pad(t, (r, r, 0, 0), mode="reflect"), k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    t = F.conv2d(F.pad(t, (0, 0, r, r), mode="reflect"), k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)
    return t.permute(0, 2, 3, 1)


# Fine texture detail: what a Gaussian of this std (fraction of the side; 2 px at 320) removes.
DETAIL_SIGMA = 1 / 160
# Correlation length of the detail-contrast field (fraction of the side; 8 px at 320).
DETAIL_CORR = 1 / 40


def perturb_detail(rng: np.random.Generator, premul: torch.Tensor, alpha: torch.Tensor, amount: float) -> torch.Tensor:
    """Per-view, spatially varying contrast of fine texture detail.

    The straight colour is split into a low-pass part (a Gaussian of std ``DETAIL_SIGMA`` of
    the side, normalised by coverage so the background does not bleed in) and the detail
    above it; the detail is multiplied by ``exp(amount * m_k(p))`` with ``m_k`` a unit-RMS
    Gaussian-correlated random field (correlation ``DETAIL_CORR`` of the side), independent
    per view: fine print and texture grain come out sharper in one view and softer in
    another, while the coarse colours stay. 0 returns the input.

    premul: (N, H, W, 3) premultiplied colour; alpha: (N, H, W, 1). Returns (N, H, W, 3) premultiplied."""
    if amount <= 0:
        return premul
    n, h, w, _ = premul.shape
    sigma_px = DETAIL_SIGMA * max(h, w)
    low = _gaussian_blur(premul, sigma_px) / _gaussian_blur(alpha, sigma_px).clamp_min(1e-6)
    straight = premul / alpha.clamp_min(1e-6)
    m = random_fourier_field(rng, n, 1, (h, w), corr_len=DETAIL_CORR).to(premul)
    m = m / m.square().mean((1, 2, 3), keepdim=True).sqrt().clamp_min(1e-12)
    out = (low + torch.exp(amount * m) * (straight - low)).clamp(0, 1)
    return torch.where(alpha > 0, out * alpha, premul)


def quantize_8bit(images: torch.Tensor) -> torch.Tensor:
    """Round [0, 1] images to 8 bits as ``fancy123.io.images.save_image`` writes a PNG and
    ``read_image`` reads it back (``round(255 x) / 255``, bit for bit)."""
    return torch.floor(images.clamp(0, 1) * 255 + 0.5) / 255.0
