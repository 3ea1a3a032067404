"""Settings of the ``camera_search`` enhancer (``enhancers.camera_search.<name>=...``); no torch."""
from __future__ import annotations

from dataclasses import dataclass

from ...config import param

MODES = ("auto", "elevation", "elevation_azimuth", "full")
METRICS = ("auto", "lpips_alex", "lpips_vgg", "mse")
OUTLINE_TERMS = ("auto", "tangency", "coherence")


@dataclass
class CameraSearchConfig:
    """Find the input image's camera in the backbone's frame: a grid search over the angles the
    convention leaves unknown, then a short gradient refinement (SPEC section 4)."""

    mode: str = param("auto", "what to search: auto (from the convention: elevation when the azimuth "
                              "is relative, elevation + azimuth when it is absolute, full when the "
                              "output is not posed like the input), elevation, "
                              "elevation_azimuth, or full (azimuth, elevation and field of view)",
                      choices=MODES)
    metric: str = param("auto", "image distance of the search: lpips_alex, lpips_vgg, mse (masked RGB + "
                                "silhouette MSE), or auto (mse when the mesh is fitted to the MV "
                                "silhouettes first; else lpips_alex when its weights are found, else mse "
                                "with a warning)", choices=METRICS)
    res: int = param(128, "side of the renders compared with the (downsampled) input (pixels)", ge=32)
    elevation_step: float = param(3.0, "coarse elevation step over -90..90 (degrees)", gt=0, le=30)
    azimuth_step: float = param(10.0, "coarse azimuth step over 0..360 (degrees; modes that search it)",
                                gt=0, le=90)
    fine_step: float = param(1.0, "fine grid step around the coarse best (degrees)", gt=0)
    fine_span: float = param(3.0, "fine grid half-width around the coarse best (degrees)", ge=0)
    fov_range: list = param([15.0, 60.0], "full mode: [min, max] field of view searched (degrees)",
                            gt=1, lt=170)
    fov_steps: int = param(6, "full mode: fields of view searched in fov_range", ge=1)
    scale_search: bool = param(False, "also search the camera distance (apparent mesh scale)")
    scales: list = param([0.8, 0.9, 1.0, 1.1, 1.25], "distance multipliers tried when scale_search", gt=0)
    refine_steps: int = param(0, "Adam steps refining the found angles after the fine grid (0: none; each "
                                 "LPIPS step costs about as much as 6 grid cameras)", ge=0)
    refine_lr: float = param(0.3, "Adam learning rate of the refinement (degrees per step)", gt=0)
    mv_fit_steps: int = param(60, "before searching, fit a copy of the mesh to the backbone's MV silhouettes "
                                  "(known cameras) by this many Adam steps on per-face Jacobians, so that a "
                                  "squeezed or bulged mesh stops pulling the search off (0: search the mesh "
                                  "as it is; the state's mesh is never changed)", ge=0)
    mv_fit_lr: float = param(0.01, "Adam learning rate of the MV-silhouette fit", gt=0)
    # 160 against 96: elevation within 2 degrees 45/48 against 44/48 on the development objects,
    # 83/92 against 73/92 on the held-out ones (docs/fidelity.md), for about twice the fit's time
    mv_fit_res: int = param(160, "MV silhouettes compared at this size in the fit (pixels; at most the "
                                 "views' own)", ge=16)
    # chosen on the development objects (elevation within 2 degrees 43/48 against 41/48), held on
    # the others (70/92 against 67/92) and in the LGM layout (docs/fidelity.md)
    mv_colors: bool = param(True, "colour the search's copy with the MV images unprojected onto it (sharper "
                                  "than a backbone's blurred vertex colours; vertices no view sees keep "
                                  "theirs)")
    mv_fit_calibration: int = param(20, "Adam steps fitting the fit's clustered stand-in to the mesh's own "
                                        "silhouettes first, so that its smaller outline does not inflate the "
                                        "mesh (0: none)", ge=0)
    mv_fit_laplacian: float = param(2e4, "weight of the mean squared Laplacian of the fit's offset", ge=0)
    outline_term: str = param("auto", "mesh-free outline consistency with the MV views in the score: tangency "
                                      "(epipolar tangency at the frontier points, fast), coherence (every outline "
                                      "point through the visual hull), or auto (coherence in elevation_azimuth mode, "
                                      "tangency in elevation and full mode; docs/fidelity.md)", choices=OUTLINE_TERMS)
    epipolar_weight: float = param(1.0, "weight of the outline term (mesh-free: a wrong mesh shape does not bias "
                                        "it) in the search's score, log(render distance) + weight * log(outline "
                                        "error + floor); 0: the render distance alone", ge=0)
    epipolar_basins: float = param(0.5, "the tangency error takes part in choosing the coarse basin only when it "
                                        "alone is this confident (1 - its best / second-best basin); below, the "
                                        "render distance chooses the basin and the tangency refines within it (the "
                                        "coherence always takes part)", ge=0, le=1)
    epipolar_floor: float = param(1.0, "noise level added to the outline error before its log, as a multiple of "
                                       "half the MV views' own error against each other at their known cameras "
                                       "(their misalignment): differences below it tell nothing (0: none)", ge=0)
    render_floor: float | None = param(None, "noise level added to the render distance before its log, as a multiple "
                                             "of the least render distance on the coarse grid (the best the search's "
                                             "copy matches the input anywhere: differences far below it tell little); "
                                             "null: 1 in elevation_azimuth mode, where it was measured, 0 (none) in the "
                                             "other modes, whose accuracy was measured without it; a number: that "
                                             "multiple in every mode", ge=0)
    term_confidence: float | None = param(None, "weight each of the score's two terms by 1 + this multiple of its own "
                                                "confidence on the coarse grid (1 - its best / second-best basin, "
                                                "alone), the weights scaled to sum to 2: the term that alone tells "
                                                "its basins apart counts more (a thin object's outline, a round "
                                                "one's print); null: 1 in elevation_azimuth mode, where it was "
                                                "measured, 0 (fixed weights) in the other modes; a number: that "
                                                "multiple in every mode", ge=0)
    ambiguity: float = param(0.1, "warn (and lower the confidence) when the second-best basin's distance "
                                  "is within this fraction of the best's", ge=0, le=1)
    chunk: int = param(16, "candidate renders per batch (memory bound)", ge=1)
    cpu_threads: int = param(1, "torch threads for the search on CPU (small ops: 1 is faster than 2 on a "
                                "busy 2-core host; 0 = as is)", ge=0)
