"""Normal accuracy: the angle between the rendered normals of a result and of the ground truth.

Chamfer distance and F-score average point distances, so fine relief (engraving, ridges,
small bumps) barely moves them; the surface orientation it changes shows in the normals.
``normal_err`` is the mean angle, in degrees, between the world-space normal maps of the two
meshes (``fancy123.render.render_normals`` at the protocol views) over the pixels both cover,
pooled over all views (each covered pixel counts once). Angles come from ``atan2(|a x b|, a.b)``,
exact near 0 where ``acos`` of a rounded dot product is not.
"""
from __future__ import annotations

import math

import torch

COVERED = 0.5  # a pixel is covered where its normal has length above this (render_normals: 1 or 0)


def normal_angles(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel angle between two normal maps and where both are defined.

    Args:
        pred, target: (N, H, W, 3) float normals, unit length on the foreground and zero on
            the background (as ``render_normals`` returns them).
    Returns:
        angles: (N, H, W) float64 degrees in [0, 180] (meaningless where not covered);
        both: (N, H, W) bool, the pixels both maps cover.
    """
    if pred.shape != target.shape or pred.ndim != 4 or pred.shape[-1] != 3:
        raise ValueError(f"normal_err wants two (N, H, W, 3) normal maps, got {tuple(pred.shape)} and "
                         f"{tuple(target.shape)}")
    a, b = pred.double(), target.to(pred.device).double()
    both = (a.norm(dim=-1) > COVERED) & (b.norm(dim=-1) > COVERED)
    a = torch.nn.functional.normalize(a, dim=-1, eps=1e-12)
    b = torch.nn.functional.normalize(b, dim=-1, eps=1e-12)
    angles = torch.rad2deg(torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1)))
    angles = angles.masked_fill((a == b).all(-1), 0.0)  # fused multiply-adds leave ~1e-16 for a x a
    return angles, both


def normal_error(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean angle (degrees) between ``pred`` and ``target`` normal maps (N, H, W, 3) over the
    pixels both cover, pooled over views; NaN when no pixel is covered by both."""
    angles, both = normal_angles(pred, target)
    count = int(both.sum())
    return float(angles[both].sum() / count) if count else math.nan


normal_error.kind = "normal"  # called with the protocol's normal maps of result and ground truth

METRICS = {"normal_err": normal_error}
