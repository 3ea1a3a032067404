"""The MV-image defect simulators on synthetic images (fancy123.backbones.view_defects)."""
import math

import numpy as np
import torch
import torch.nn.functional as F

from fancy123.backbones import view_defects as vd
from fancy123.backbones.defects import defect_rng


def rng(i: int = 0) -> np.random.Generator:
    return np.random.default_rng(i)


def radial_power(field: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Power per integer radial wave number (cycles per side) of (N, H, W, C) fields."""
    f = field.permute(0, 3, 1, 2).double()
    p = torch.fft.fft2(f).abs().square().sum((0, 1)).numpy()
    h, w = p.shape
    ky = np.fft.fftfreq(h) * h
    kx = np.fft.fftfreq(w) * w
    r = np.rint(np.hypot(ky[:, None], kx[None, :])).astype(int)
    return np.arange(r.max() + 1), np.bincount(r.ravel(), p.ravel())


def bilinear_grid_residual(field: torch.Tensor, grid: int) -> float:
    """Relative RMS of what a ``grid`` x ``grid`` offset lattice, bilinearly upsampled with
    align_corners=True (the appearance enhancer's field), cannot represent of (N, H, W, 2)
    fields, by the exact separable least-squares fit."""
    n, h, w, _ = field.shape

    def basis(size: int) -> torch.Tensor:  # (size, grid): column j = node j's hat function
        return F.interpolate(torch.eye(grid, dtype=torch.float64)[None], size=size, mode="linear",
                             align_corners=True)[0].T

    by, bx = basis(h), basis(w)
    py, px = torch.linalg.pinv(by), torch.linalg.pinv(bx)
    d = field.double().permute(0, 3, 1, 2)  # (N, 2, H, W)
    fit = by @ (py @ d @ px.T) @ bx.T
    return float((d - fit).square().sum().sqrt() / d.square().sum().sqrt())


def test_fourier_field_is_resolution_independent_and_exact():
    a = vd.random_fourier_field(rng(5), 2, 2, (40, 60), cycles=(1, 3), modes=4)
    b = vd.random_fourier_field(rng(5), 2, 2, (80, 120), cycles=(1, 3), modes=4)
    # the same continuous field at twice the resolution: pixel (i, j) of a lies between
    # pixels (2i, 2j) and (2i+1, 2j+1) of b
    mid = 0.25 * (b[:, 0::2, 0::2] + b[:, 1::2, 0::2] + b[:, 0::2, 1::2] + b[:, 1::2, 1::2])
    assert torch.allclose(a, mid, atol=0.02 * float(a.abs().max()))
    # against the direct sum at one pixel
    r = rng(5)
    length = r.uniform(1, 3, (2, 4))
    ang = r.uniform(0, 2 * math.pi, (2, 4))
    k = np.stack([length * np.cos(ang), length * np.sin(ang)], -1)
    phase = r.uniform(0, 2 * math.pi, (2, 4))
    amp = r.standard_normal((2, 4, 2)) / math.sqrt(2)
    y, x = 7, 11
    p = np.array([(x + 0.5) / 60, (y + 0.5) / 40])
    direct = (amp[1] * np.cos(2 * math.pi * (k[1] @ p) + phase[1])[:, None]).sum(0)
    assert np.allclose(direct, a[1, y, x].numpy(), atol=1e-5)


def test_warp_fields_have_their_rms_and_band():
    smooth = vd.warp_fields(rng(1), 6, (320, 320), 3.0, vd.SMOOTH_CYCLES)
    fine = vd.warp_fields(rng(2), 6, (320, 320), 1.0, vd.fine_cycles(16.0))
    assert torch.allclose(smooth.square().sum(-1).mean((1, 2)).sqrt(), torch.full((6,), 3.0), rtol=1e-4)
    assert torch.allclose(fine.square().sum(-1).mean((1, 2)).sqrt(), torch.full((6,), 1.0), rtol=1e-4)
    assert not torch.allclose(smooth[0], smooth[1])  # independent per view
    k, p = radial_power(fine)
    assert p[(k >= 11) & (k <= 21)].sum() > 0.9 * p.sum()  # wavelength about 1/16 of the view
    k, p = radial_power(smooth)
    assert p[k <= 3].sum() > 0.9 * p.sum()
    assert torch.equal(vd.warp_fields(rng(1), 2, (8, 8), 0.0, vd.SMOOTH_CYCLES), torch.zeros(2, 8, 8, 2))


def test_fine_field_is_not_what_the_appearance_grid_represents():
    # the appearance enhancer corrects with a 20 x 20 bilinear offset lattice: it fits the
    # smooth field closely but can hardly represent the fine one (wavelength < 2 cells)
    smooth = vd.warp_fields(rng(3), 4, (320, 320), 3.0, vd.SMOOTH_CYCLES)
    fine = vd.warp_fields(rng(4), 4, (320, 320), 1.0, vd.fine_cycles(16.0))
    assert bilinear_grid_residual(smooth, 20) < 0.05
    assert bilinear_grid_residual(fine, 20) > 0.8
    # nor is the smooth field exactly a coarse lattice of the old simulator's form
    assert bilinear_grid_residual(smooth, 4) > 0.1


def test_warp_images_reads_back_the_field_on_a_ramp():
    disp = vd.warp_fields(rng(3), 2, (48, 48), 2.5, vd.SMOOTH_CYCLES)
    ramp = (torch.arange(48.0) + 0.5).expand(2, 48, 48)[..., None]
    out = vd.warp_images(ramp, disp)[..., 0]
    inner = (slice(None), slice(8, -8), slice(8, -8))
    assert torch.allclose(out[inner] - ramp[..., 0][inner], disp[..., 0][inner], atol=1e-3)


def test_compose_warps_equals_warping_twice():
    first = vd.warp_fields(rng(5), 2, (64, 64), 2.0, vd.SMOOTH_CYCLES)
    then = vd.warp_fields(rng(6), 2, (64, 64), 1.0, vd.SMOOTH_CYCLES)
    img = vd.random_fourier_field(rng(7), 2, 3, (64, 64), cycles=(1, 3))
    twice = vd.warp_images(vd.warp_images(img, first), then)
    once = vd.warp_images(img, vd.compose_warps(first, then))
    summed = vd.warp_images(img, first + then)  # not the composition
    inner = (slice(None), slice(6, -6), slice(6, -6))
    err = lambda a: float((a - twice)[inner].square().mean().sqrt())  # noqa: E731
    assert err(once) < 0.01 * float(img.square().mean().sqrt())  # bilinear resampling twice vs once
    assert err(once) < 0.3 * err(summed)


def test_normal_noise_is_smooth_and_has_its_rms_angle():
    n = torch.zeros(2, 160, 160, 3)
    n[:, 20:140, 20:140] = F.normalize(torch.tensor([0.3, 0.2, 1.0]), dim=0)
    out = vd.perturb_normals(rng(8), n, 5.0, 0.05)
    fg = n.norm(dim=-1) > 0.5
    assert torch.equal(out[~fg], n[~fg])  # background stays zero
    assert torch.allclose(out[fg].norm(dim=-1), torch.ones(int(fg.sum())), atol=1e-5)
    ang = torch.rad2deg(torch.acos((out * n).sum(-1).clamp(-1, 1)))
    rms = float(ang[fg].square().mean().sqrt())
    assert 4.8 < rms < 5.2, rms
    # smooth over ~8 px at 160 (0.05 of the side): neighbours tilt alike, distant pixels do not
    tilt = (out - n)[:, 20:140, 20:140]
    def corr(lag):
        a, b = tilt[:, :, :-lag], tilt[:, :, lag:]
        return float((a * b).sum() / (a.square().sum() * b.square().sum()).sqrt())
    assert corr(1) > 0.95 and corr(8) < 0.8 and corr(40) < 0.2
    assert torch.equal(vd.perturb_normals(rng(8), n, 0.0, 0.05), n)


def test_color_jitter_changes_each_view_globally_and_not_the_background():
    img = torch.rand(6, 32, 32, 3) * 0.5 + 0.25
    alpha = torch.zeros(6, 32, 32, 1)
    alpha[:, 4:28, 4:28] = 1.0
    premul = img * alpha
    out = vd.color_jitter(rng(9), premul, alpha, 0.03)
    assert torch.equal(out[alpha[..., 0] == 0], premul[alpha[..., 0] == 0])
    # per view and channel an affine map of the colour: fit it back
    fg = alpha[0, ..., 0] > 0
    slopes = []
    for k in range(6):
        for c in range(3):
            x, y = premul[k][fg][:, c], out[k][fg][:, c]
            slope = float(((x - x.mean()) * (y - y.mean())).sum() / (x - x.mean()).square().sum())
            slopes.append(slope)
            assert torch.allclose(y, slope * x + (y - slope * x).mean(), atol=1e-5)
    slopes = np.array(slopes)
    assert 0.005 < np.std(slopes) < 0.1  # a few percent, different per view and channel
    assert torch.equal(vd.color_jitter(rng(9), premul, alpha, 0.0), premul)


def test_detail_noise_changes_fine_detail_not_the_coarse_colour():
    coarse = vd.random_fourier_field(rng(10), 2, 3, (160, 160), cycles=(0.5, 2)) * 0.05 + 0.5
    detail = vd.random_fourier_field(rng(11), 2, 3, (160, 160), cycles=(30, 50)) * 0.05
    img = (coarse + detail).clamp(0, 1)
    alpha = torch.ones(2, 160, 160, 1)
    out = vd.perturb_detail(rng(12), img, alpha, 0.3)
    change = out - img
    # the change is fine detail: a blur of 4 px keeps coarse colour and removes most of it
    blur = vd._gaussian_blur
    assert float(blur(change, 4.0).square().mean()) < 0.05 * float(change.square().mean())
    rel = float(change.square().mean().sqrt() / detail.square().mean().sqrt())
    assert 0.15 < rel < 0.6, rel  # about amount x the detail
    # a flat image has no detail to perturb
    flat = torch.full((1, 32, 32, 3), 0.4)
    assert torch.allclose(vd.perturb_detail(rng(12), flat, torch.ones(1, 32, 32, 1), 0.3), flat, atol=1e-6)
    assert torch.equal(vd.perturb_detail(rng(12), img, alpha, 0.0), img)


def test_quantize_matches_a_png_round_trip(tmp_path):
    from fancy123.io.images import read_image, save_image

    img = torch.rand(17, 23, 3)
    save_image(img, tmp_path / "q.png")
    assert torch.equal(vd.quantize_8bit(img), read_image(tmp_path / "q.png"))


def test_defect_streams_are_independent_and_per_object():
    a = defect_rng(0, "lion", "mv_warp").standard_normal(4)
    assert np.array_equal(a, defect_rng(0, "lion", "mv_warp").standard_normal(4))
    for other in (defect_rng(1, "lion", "mv_warp"), defect_rng(0, "mug", "mv_warp"),
                  defect_rng(0, "lion", "mv_warp_fine")):
        assert not np.allclose(a, other.standard_normal(4))
