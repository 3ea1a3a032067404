"""Per-view image metrics: PSNR, SSIM and silhouette IoU, averaged over views."""
from __future__ import annotations

import kornia.metrics
import torch

PSNR_CAP = 100.0  # dB, returned for a view whose MSE is 0 (identical images)


def _check_images(pred: torch.Tensor, target: torch.Tensor, name: str) -> None:
    if pred.shape != target.shape or pred.ndim != 4 or pred.shape[-1] != 3:
        raise ValueError(f"{name} wants two (N, H, W, 3) images, got {tuple(pred.shape)} and {tuple(target.shape)}")


def psnr_per_view(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """PSNR of each view, data range 1.

    Args:
        pred, target: (N, H, W, 3) float RGB in [0, 1].
        mask: optional (N, H, W) bool/float; only pixels with mask > 0.5 count. A view with an
            empty mask gets NaN.

    Returns:
        (N,) float64 PSNR in dB, capped at ``PSNR_CAP`` (100 dB, i.e. MSE clamped to 1e-10).
    """
    _check_images(pred, target, "psnr")
    # float32 is exact enough for PSNR up to the cap (relative error ~1e-7 on the MSE) and
    # faster than float64 on CPU; the log is taken in float64.
    d = pred.float() - target.float()
    d.square_()  # in place: one (N, H, W, 3) temporary instead of three
    if mask is None:
        mse = d.flatten(1).mean(1)
    else:
        if mask.shape != pred.shape[:3]:
            raise ValueError(f"psnr mask must be (N, H, W) = {tuple(pred.shape[:3])}, got {tuple(mask.shape)}")
        m = (mask > 0.5).to(d.dtype)
        mse = (d.mean(-1) * m).flatten(1).sum(1) / m.flatten(1).sum(1)  # 0/0 -> NaN for an empty mask
    return -10.0 * torch.log10(mse.double().clamp_min(10.0 ** (-PSNR_CAP / 10.0)))


def psnr(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> float:
    """Mean over views of the per-view PSNR (not the PSNR of the mean MSE), data range 1, over
    all pixels (or the masked ones). pred, target: (N, H, W, 3) in [0, 1]; see :func:`psnr_per_view`."""
    return float(psnr_per_view(pred, target, mask).mean())


def ssim(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean SSIM over views, channels and pixels (``kornia.metrics.ssim``).

    Gaussian window 11 (sigma 1.5), data range 1, ``padding="valid"`` (only pixels whose whole
    window lies inside the image, as in the SSIM paper's MATLAB code and scikit-image) and
    ``eps=0`` so identical images score exactly 1.

    Args:
        pred, target: (N, H, W, 3) float RGB in [0, 1], H and W >= 11.
    """
    _check_images(pred, target, "ssim")
    a = pred.permute(0, 3, 1, 2).float()
    b = target.permute(0, 3, 1, 2).float()
    return float(kornia.metrics.ssim(a, b, 11, max_val=1.0, eps=0.0, padding="valid").mean())


def silhouette_iou(pred_alpha: torch.Tensor, target_alpha: torch.Tensor, threshold: float = 0.5) -> float:
    """Mean over views of the IoU of the binarised silhouettes (alpha > threshold).

    Args:
        pred_alpha, target_alpha: (N, H, W) or (H, W) float alpha in [0, 1].

    A view where both silhouettes are empty counts as IoU 1.
    """
    if pred_alpha.shape != target_alpha.shape:
        raise ValueError(f"silhouette_iou: shapes differ {tuple(pred_alpha.shape)} vs {tuple(target_alpha.shape)}")
    a = (pred_alpha > threshold).reshape(-1, *pred_alpha.shape[-2:]).flatten(1)
    b = (target_alpha > threshold).reshape(-1, *target_alpha.shape[-2:]).flatten(1)
    inter = (a & b).sum(1).double()
    union = (a | b).sum(1).double()
    iou = torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))
    return float(iou.mean())


psnr.kind = "image"
ssim.kind = "image"
silhouette_iou.kind = "image"

METRICS = {"psnr": psnr, "ssim": ssim, "silhouette_iou": silhouette_iou}
