"""Settings of the ``fidelity`` enhancer (``enhancers.fidelity.<name>=...``); no torch."""
from __future__ import annotations

from dataclasses import dataclass

from ...config import param, section
from ..camera_search.config import CameraSearchConfig


@dataclass
class FidelityConfig:
    """Deform the mesh to match the input image through per-face Jacobians (a Poisson solve keeps
    it smooth), then unproject the input image onto it (paper sec. 3.4, SPEC section 4)."""

    variables: str = param("jacobians", "what Adam optimises: jacobians (per face, positions by the Poisson "
                                        "solve) or vertices (per-vertex offsets, for comparison)",
                           choices=["jacobians", "vertices"])
    iterations: int = param(200, "Adam steps on the per-face Jacobians (0: no deformation)", ge=0)
    lr: float = param(0.01, "Adam learning rate of the Jacobians", gt=0)
    # the paper's weights; the reference code's (RGB 0.1, alpha 1.0) fit the input view closer but
    # the other 23 views and CD worse on average (docs/fidelity.md, "Loss weights")
    w_rgb: float = param(1.0, "weight of MSE(render RGB on white, input RGB on white)", ge=0)
    w_alpha: float = param(0.1, "weight of MSE(render coverage, input alpha)", ge=0)
    w_laplacian: float = param(1e5, "weight of the mean squared umbrella Laplacian", ge=0)
    laplacian_of: str = param("offset", "what the Laplacian term measures: offset (L (V' - V0), the "
                                        "deformation; the mesh keeps its detail) or positions (L V', the "
                                        "paper's form; it also smooths the backbone's own detail)",
                              choices=["offset", "positions"])
    w_mv_alpha: float = param(0.1, "weight of MSE(mesh coverage, MV image alpha) over the backbone's MV "
                                    "views (0: the paper's input-only loss)", ge=0)
    mv_res: int = param(96, "MV silhouettes compared at this size", ge=16)
    opt_res: int = param(256, "render and compare at this size (the input is area-downsampled)", ge=32)
    unproject_input: bool = param(True, "after deforming, overwrite colours with the input image where "
                                        "it sees the surface (false: deformation only)")
    min_cos: float = param(0.2, "input unprojection: vertices more grazing than this cosine keep their colour",
                           ge=0, lt=1)
    erode_px: int = param(1, "input unprojection: erosion of the input's alpha mask (pixels)", ge=0)
    depth_tol: float = param(0.01, "input unprojection: relative front-surface depth tolerance", ge=0)
    cpu_threads: int = param(1, "torch threads for the loop on CPU (0 = as is)", ge=0)
    camera: CameraSearchConfig = section(CameraSearchConfig, "camera search run when the state has no input "
                                                             "camera (enhancers.fidelity.camera.<key>)")
