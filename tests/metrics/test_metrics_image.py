"""PSNR / SSIM / silhouette IoU on real images made from the bundled object's texture."""
import math

import kornia
import numpy as np
import pytest
import torch
from skimage.metrics import structural_similarity

from fancy123.io import load_gso_object
from fancy123.metrics import image
from fancy123.metrics.image import PSNR_CAP, psnr, psnr_per_view, silhouette_iou, ssim


@pytest.fixture(scope="module")
def views(example_object):
    """(4, 256, 256, 3) views: the object's texture and three flips/rotations of it."""
    tex = load_gso_object(example_object).texture.float()
    return torch.stack([tex, tex.flip(1), tex.flip(0), tex.rot90(1, (0, 1))])


def blur(x, sigma=2.0):
    return kornia.filters.gaussian_blur2d(x.permute(0, 3, 1, 2), (13, 13), (sigma, sigma)).permute(0, 2, 3, 1)


def test_identical_images_hit_the_caps(views):
    assert psnr(views, views) == PSNR_CAP == 100.0
    assert ssim(views, views) == pytest.approx(1.0, abs=1e-6)


def test_blur_scores_worse_and_more_blur_worse_still(views):
    mild, strong = blur(views, 1.0), blur(views, 3.0)
    assert 15 < psnr(strong, views) < psnr(mild, views) < PSNR_CAP
    assert ssim(strong, views) < ssim(mild, views) < 0.99


def test_psnr_value_and_per_view_mean():
    target = torch.full((2, 16, 16, 3), 0.5)
    pred = target.clone()
    pred[0] += 0.1   # MSE 1e-2 -> 20 dB
    pred[1] += 0.01  # MSE 1e-4 -> 40 dB
    assert psnr_per_view(pred, target).tolist() == pytest.approx([20.0, 40.0])
    # the mean of per-view PSNR, not the PSNR of the mean MSE (which would be ~22.97 dB)
    assert psnr(pred, target) == pytest.approx(30.0)
    assert -10 * math.log10((1e-2 + 1e-4) / 2) == pytest.approx(22.967, abs=1e-3)


def test_psnr_mask_ignores_pixels_outside(views):
    pred = views.clone()
    pred[:, :128] = 1 - pred[:, :128]
    mask = torch.zeros(views.shape[:3], dtype=torch.bool)
    mask[:, 128:] = True
    assert psnr(pred, views, mask) == PSNR_CAP
    assert psnr(pred, views) < 20
    assert psnr(pred, views, ~mask) < psnr(pred, views)


def test_ssim_matches_scikit_image(views):
    pred = blur(views, 1.5)
    ref = np.mean([structural_similarity(p.numpy(), t.numpy(), channel_axis=-1, data_range=1.0,
                                         gaussian_weights=True, sigma=1.5, use_sample_covariance=False)
                   for p, t in zip(pred, views)])
    assert ssim(pred, views) == pytest.approx(ref, abs=2e-3)


def test_silhouette_iou():
    a = torch.zeros(2, 10, 10)
    b = torch.zeros(2, 10, 10)
    a[0, :5] = 1.0   # 50 px
    b[0, :, :5] = 0.9  # 50 px, overlap 25 -> IoU 25 / 75
    a[1, 2:4, 2:4] = b[1, 2:4, 2:4] = 0.7
    assert silhouette_iou(a, b) == pytest.approx((1 / 3 + 1) / 2)
    assert silhouette_iou(a, a) == 1.0
    assert silhouette_iou(torch.zeros(4, 4), torch.zeros(4, 4)) == 1.0  # both empty
    assert silhouette_iou(a * 0.4, a) == 0.0  # below threshold


def test_metric_registry():
    assert set(image.METRICS) == {"psnr", "ssim", "silhouette_iou"}
    assert all(f.kind == "image" for f in image.METRICS.values())


def test_shape_errors(views):
    with pytest.raises(ValueError, match="N, H, W, 3"):
        psnr(views, views[:2])
    with pytest.raises(ValueError, match="N, H, W, 3"):
        ssim(views.permute(0, 3, 1, 2), views.permute(0, 3, 1, 2))
