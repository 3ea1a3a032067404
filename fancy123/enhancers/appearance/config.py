"""Settings of the ``appearance`` enhancer (``enhancers.appearance.<name>=...``).

Kept free of torch so the registry can import it at start-up. ``docs/appearance.md`` explains
each setting and lists the options that were tried and removed.
"""
from __future__ import annotations

from dataclasses import dataclass

from ...config import param
from ..unproject import UnprojectionSettings


@dataclass
class AppearanceConfig(UnprojectionSettings):
    """One G x G x 2 offset grid per MV image, optimised so that the unprojected-then-re-rendered
    mesh equals the warped images (paper sec. 3.3); the unprojection settings are
    :class:`UnprojectionSettings`."""

    # the paper's settings
    grid: int = param(20, "G, offset-grid nodes per side for a grid_ref_res view (one per 16 px)", ge=2)
    grid_ref_res: int = param(320, "view side at which G = grid; G shrinks with smaller views "
                                   "(G = grid * res / grid_ref_res, >= 4), never grows", ge=1)
    iterations: int = param(100, "Adam steps (0: the warps stay zero, i.e. direct unprojection)", ge=0)
    lr: float = param(0.1, "Adam learning rate, in full-resolution pixels", gt=0)
    w_rgb: float = param(1.0, "weight of the RGB term (re-rendered mesh vs warped images)", ge=0)
    w_alpha: float = param(1.0, "weight of the alpha term (mesh coverage vs warped alpha)", ge=0)
    w_smooth: float = param(0.001, "weight of the smoothness of the offset grids", ge=0)
    # ours
    opt_res: int = param(160, "optimise at most at this view size; fields stay in full-res pixels "
                              "(0 = full size)", ge=0)
    # Off by default: with realistic normal maps (their own residual misalignment and angular
    # noise) it cost 0.05-0.06 dB of 24-view PSNR at every residual 0-3 px (docs/results.md,
    # "The normal anchor"); it helped only when the normal maps carried exactly their view's warp.
    w_normal: float = param(0.0, "weight of MSE(warped MV normal maps, mesh normals), anchoring the "
                                 "views to the geometry; no effect when the views have no normals", ge=0)
    # Not in the paper: the backbone's own colours as one more, low-weight observation of each
    # vertex. They lie on the backbone's own surface, while the views land on it wherever its
    # shape is off. Of 0 (the paper), 0.5, 1 and 2, 0.5 had the best LPIPS and most of the PSNR
    # and SSIM gain on the development objects (docs/appearance.md, "The backbone's colours").
    w_prior: float = param(0.5, "the backbone's colour enters each vertex some view colours with this "
                                "unprojection weight (a frontal view weighs 1; 0: the views alone, as the "
                                "paper)", ge=0)
    band_px: int = param(16, "alpha term evaluated this close to a silhouette (full-res px)", ge=0)
    cpu_threads: int = param(1, "torch threads for the loop on CPU (small ops: 1 is faster than 2; "
                                "0 = as is)", ge=0)
    save_views: bool = param(True, "write the warped views as <stage>_views.png")
