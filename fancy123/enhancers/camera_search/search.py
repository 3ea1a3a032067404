"""The camera search itself: score candidate input cameras by comparing renders of the mesh
(first fitted to the backbone's MV silhouettes, :mod:`.mv_fit`) with the input image, find the
best basin of a coarse grid, refine it on a fine grid and by gradient descent, and say how sure
the answer is.

Angles are degrees in the project frame (``fancy123.cameras``); a candidate is (elevation,
azimuth) at a field of view and a distance multiplier ``scale`` applied to the convention's
input camera (orthographic conventions: ``scale`` multiplies the view extent).
"""
from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from ...cameras import Cameras
from ...conventions import Convention
from ...render import render_rgba
from ...state import InputError, Mesh, Views
from . import coherence, tangency
from .config import CameraSearchConfig
from .mv_fit import MVFit, filled_alpha, fit_to_views

log = logging.getLogger(__name__)
WHITE = (1.0, 1.0, 1.0)


@dataclass
class CameraEstimate:
    """A found input camera and how sure the search is about it.

    Attributes:
        elevation, azimuth: degrees; scale: distance (orthographic: extent) multiplier;
        fov_y_deg: vertical field of view (None: orthographic).
        loss: the search metric at the camera; iou: input-view silhouette IoU there.
        confidence: relative gap (in [0, 1]) between the best and the second-best basin of the
            coarse grid (1 - best / second); near 0 means two cameras explain the input equally.
        runner_up: (elevation, azimuth, score) of the second-best basin (the score: see
            :class:`CandidateScores`), or None.
        seconds: wall time of the search (the MV fit included).
        mv_fit: (silhouette loss before, after, seconds) of the MV-silhouette fit, None without one;
            ``loss`` and ``iou`` are of the fitted mesh then.
        metric: the metric searched with (what ``auto`` resolved to).
        outline_px: RMS outline error of the input's silhouette against the MV views' at the
            camera (input-image pixels, each error capped at ``tangency.TRUNCATE``; ``outline_term``
            says which error: ``tangency`` or ``coherence``), None when it took no part
            (``epipolar_weight`` 0, no views).
        term_weights: (render, outline) weights of the score's two terms (:func:`term_weights`),
            None without an outline term.
    """

    elevation: float
    azimuth: float
    scale: float
    fov_y_deg: float | None
    loss: float
    iou: float
    confidence: float
    runner_up: tuple[float, float, float] | None = None
    seconds: float = 0.0
    evaluated: int = 0
    notes: list[str] = field(default_factory=list)
    mv_fit: tuple[float, float, float] | None = None
    metric: str = ""
    outline_px: float | None = None
    outline_term: str = ""
    term_weights: tuple[float, float] | None = None

    def cameras(self, conv: Convention, res: int | tuple[int, int], device=None) -> Cameras:
        """The camera as a one-camera batch rendering at ``res``."""
        return make_cameras(conv, [self.elevation], [self.azimuth], self.scale, self.fov_y_deg, res, device)


def make_cameras(conv: Convention, elevation, azimuth, scale, fov_y_deg: float | None, res, device=None) -> Cameras:
    """Cameras of the convention's input optics at the given angles (sequences or tensors, degrees).

    Perspective: distance ``input_distance * scale``, corrected for a field of view other than the
    convention's so that the object keeps its apparent size; ``scale`` may be a tensor (refinement)."""
    if conv.input_fov_y_deg is None:
        return Cameras.from_orbit(elevation, azimuth, conv.input_distance, res,
                                  ortho_extent=float(conv.ortho_extent) * float(scale), device=device)
    fov = conv.input_fov_y_deg if fov_y_deg is None else fov_y_deg
    fov_factor = math.tan(math.radians(conv.input_fov_y_deg) / 2) / math.tan(math.radians(fov) / 2)
    return Cameras.from_orbit(elevation, azimuth, conv.input_distance * fov_factor * scale, res, fov_y_deg=fov,
                              device=device)


class ViewScorer:
    """Distances between the input image and renders of one mesh, at one search resolution.

    ``input_image``: (H, W, 4) straight RGBA; it is composited on white and area-downsampled to
    ``cfg.res`` (renders are made at that size directly)."""

    def __init__(self, mesh: Mesh, input_image: torch.Tensor, conv: Convention, cfg: CameraSearchConfig,
                 renderer=None, fitted: bool = False):
        h, w = input_image.shape[:2]
        if h != w:
            raise InputError(f"camera_search: the input image must be square (recentred), got {h}x{w}")
        self.mesh, self.conv, self.cfg, self.renderer = mesh, conv, cfg, renderer
        self.res = min(cfg.res, h)
        self.target_rgb, self.target_alpha = target_images(input_image.to(mesh.device), self.res)
        self.input_alpha = input_image[..., 3]  # full size, for the tangency's outline
        if float(self.target_alpha.sum()) <= 0:
            raise InputError("camera_search: the input image's alpha is empty (no object to match); "
                             "give an RGBA picture with the object opaque, or input_background_removal=rembg")
        self.lpips = None
        self.metric = search_metric(cfg.metric, fitted)
        if self.metric.startswith("lpips"):
            from ...metrics.lpips import get_lpips
            self.lpips = get_lpips(self.metric.split("_")[1], device=mesh.device)

    def render(self, cams: Cameras) -> torch.Tensor:
        """(N, res, res, 4) renders on white."""
        return render_rgba(self.mesh, cams, background=WHITE, renderer=self.renderer)

    def distance(self, renders: torch.Tensor) -> torch.Tensor:
        """(N,) metric of renders (N, res, res, 4) against the input."""
        rgb, alpha = renders[..., :3], renders[..., 3]
        if self.lpips is not None:
            x = rgb.permute(0, 3, 1, 2) * 2 - 1
            y = (self.target_rgb.permute(2, 0, 1)[None] * 2 - 1).expand_as(x)
            return self.lpips(x, y)
        return masked_mse(rgb, alpha, self.target_rgb, self.target_alpha)

    def iou(self, renders: torch.Tensor) -> torch.Tensor:
        """(N,) silhouette IoU (alpha > 0.5) with the input."""
        a, b = renders[..., 3] > 0.5, (self.target_alpha > 0.5)[None]
        inter = (a & b).flatten(1).sum(1).float()
        union = (a | b).flatten(1).sum(1).float().clamp_min(1)
        return inter / union

    def score(self, elevation: np.ndarray, azimuth: np.ndarray, scale: float, fov: float | None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Metric and IoU (both (N,) numpy) of the cameras at the given angle pairs."""
        losses, ious = [], []
        with torch.no_grad():
            for i in range(0, len(elevation), self.cfg.chunk):
                cams = make_cameras(self.conv, elevation[i:i + self.cfg.chunk], azimuth[i:i + self.cfg.chunk],
                                    scale, fov, self.res, self.mesh.device)
                r = self.render(cams)
                losses.append(self.distance(r).cpu())
                ious.append(self.iou(r).cpu())
        return torch.cat(losses).numpy().astype(np.float64), torch.cat(ious).numpy().astype(np.float64)


def target_images(input_image: torch.Tensor, res: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The input (H, W, 4) straight RGBA as (res, res, 3) RGB on white and (res, res) alpha."""
    img = input_image.float()
    rgb = img[..., :3] * img[..., 3:] + (1 - img[..., 3:])
    small = F.interpolate(torch.cat([rgb, img[..., 3:]], -1).permute(2, 0, 1)[None], size=(res, res),
                          mode="area")[0].permute(1, 2, 0)
    return small[..., :3], small[..., 3]


def search_metric(name: str, fitted: bool = False) -> str:
    """The metric ``auto`` stands for: ``mse`` for a mesh fitted to the MV silhouettes first
    (``fitted``: its outline is then evidence, and masked MSE, which compares outlines, was the
    more accurate search; docs/fidelity.md), else ``lpips_alex`` when its weights are found (more
    robust to a wrong outline), else ``mse`` with a warning saying where the weights go, so the
    stage runs without network weights. Other names are returned as they are."""
    if name != "auto":
        return name
    if fitted:
        return "mse"
    from ...metrics.lpips import resolve_weights
    try:
        resolve_weights("alex")
    except FileNotFoundError as exc:
        log.warning("camera_search: %s; searching with metric=mse instead (less accurate: "
                    "docs/fidelity.md)", exc)
        return "mse"
    return "lpips_alex"


def masked_mse(rgb: torch.Tensor, alpha: torch.Tensor, target_rgb: torch.Tensor, target_alpha: torch.Tensor
               ) -> torch.Tensor:
    """(N,) mean squared RGB error over the union of the silhouettes plus the silhouette MSE.
    rgb (N, H, W, 3), alpha (N, H, W); targets (H, W, 3), (H, W)."""
    union = torch.maximum(alpha, target_alpha[None]).clamp_min(0)
    err = (rgb - target_rgb[None]).square().sum(-1)
    rgb_term = (err * union).flatten(1).sum(1) / union.flatten(1).sum(1).clamp_min(1.0)
    return rgb_term + (alpha - target_alpha[None]).square().flatten(1).mean(1)


def _log(x: np.ndarray) -> np.ndarray:
    """log of distances, floored (a perfect match would be log 0)."""
    return np.log(np.maximum(x, 1e-12))


class CandidateScores:
    """The search's score of candidate cameras: ``log(render distance) + w log(outline error +
    floor)`` (the product of the two, scale-free), or the log of the render distance alone without
    an outline scorer. The render distance sees colour (front from back); the outline error (the
    epipolar tangency of :mod:`.tangency` or the coherence of :mod:`.coherence`) sees the
    outlines' geometry with no mesh, so a mesh whose shape is off does not pull it. ``floor`` is
    the error that the views' own misalignment makes at the true camera (half their error against
    each other): below it, a lower error is luck, and the render distance decides.
    ``term_weights`` (render, outline) multiply the two logs; :func:`term_weights` sets them from
    the coarse grid, (1, 1) until then. Counts the cameras scored in ``evaluated``."""

    def __init__(self, scorer: ViewScorer, outline, weight: float, floor: float = 0.0):
        self.scorer, self.outline, self.weight, self.floor = scorer, outline, weight, floor
        self.render_floor = 0.0  # set from the coarse grid (search_camera)
        self.term_weights = (1.0, 1.0)  # likewise
        self.evaluated = 0

    def render_log(self, loss: np.ndarray) -> np.ndarray:
        """log(render distance + floor), (N,) float64."""
        return _log(loss + self.render_floor)

    def outline_log(self, tan: np.ndarray) -> np.ndarray:
        """log(outline error + floor), (N,) float64."""
        return _log(tan + self.floor)

    def combine(self, loss: np.ndarray, tan: np.ndarray | None) -> np.ndarray:
        """The score of render distances and outline errors (or None), each (N,) float64."""
        w_render, w_outline = self.term_weights
        score = w_render * self.render_log(loss)
        return score if tan is None else score + w_outline * self.weight * self.outline_log(tan)

    def __call__(self, elevation: np.ndarray, azimuth: np.ndarray, scale: float, fov
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """(score, render distance, IoU, outline error or None), each (N,) float64."""
        loss, iou = self.scorer.score(elevation, azimuth, scale, fov)
        self.evaluated += loss.size
        tan = None
        if self.outline is not None:
            tan = self.outline.cost(make_cameras(self.scorer.conv, elevation, azimuth, scale, fov, self.scorer.res,
                                                 "cpu"))
        return self.combine(loss, tan), loss, iou, tan


def _best_basin(grid: np.ndarray, ee: np.ndarray, aa: np.ndarray, search_az: bool
                ) -> tuple[float, float, float, tuple[float, float, float] | None, float]:
    """The best basin of a coarse grid of log-scores (elevation x azimuth): its elevation, azimuth
    and score, the runner-up basin (elevation, azimuth, score) or None, and the confidence
    ``1 - exp(best - second)`` (1 - the ratio of the distances; the grid's worst value stands in
    for a missing second basin)."""
    basins = _basins(grid if search_az else grid[:, 0], wrap_azimuth=True)
    b0 = basins[0]
    el0, az0, best = float(ee[b0]), float(aa[b0]), float(grid[b0])
    runner = None
    if len(basins) > 1:
        b1 = basins[1]
        runner = (float(ee[b1]), float(aa[b1]), float(grid[b1]))
    second = runner[2] if runner else float(grid.max())
    return el0, az0, best, runner, float(np.clip(1 - math.exp(min(best - second, 0.0)), 0, 1))


def _basins(loss: np.ndarray, wrap_azimuth: bool) -> list[tuple[int, ...]]:
    """Indices of the local minima of a 1D (elevation) or 2D (elevation x azimuth) grid, best first;
    azimuth wraps around when ``wrap_azimuth``."""
    if loss.ndim == 1:
        loss = loss[:, None]
    n_el, n_az = loss.shape
    pad_el = np.pad(loss, ((1, 1), (0, 0)), constant_values=np.inf)
    if n_az > 1 and wrap_azimuth:
        pad = np.pad(pad_el, ((0, 0), (1, 1)), mode="wrap")
    else:
        pad = np.pad(pad_el, ((0, 0), (1, 1)), constant_values=np.inf)
    centre = pad[1:-1, 1:-1]
    is_min = np.ones_like(centre, dtype=bool)
    for de, da in itertools.product((-1, 0, 1), repeat=2):
        if de == 0 and da == 0:
            continue
        nb = pad[1 + de: 1 + de + n_el, 1 + da: 1 + da + n_az]
        is_min &= centre <= nb
    idx = np.argwhere(is_min)
    order = np.argsort(loss[idx[:, 0], idx[:, 1]], kind="stable")
    return [tuple(int(x) for x in idx[i]) for i in order]


def search_proxy(mesh: Mesh, views: Views, cfg: CameraSearchConfig, renderer=None) -> MVFit:
    """The copy of ``mesh`` the search renders: fitted to the MV silhouettes (``cfg.mv_fit_*``)
    and, with ``cfg.mv_colors``, coloured by the MV images unprojected onto it (the fitted
    shape lines up with the views better than the backbone's own)."""
    fit = fit_to_views(mesh, views, cfg.mv_fit_steps, cfg.mv_fit_lr, cfg.mv_fit_res, cfg.mv_fit_laplacian, renderer,
                       calibration_steps=cfg.mv_fit_calibration)
    if cfg.mv_colors and views is not None and len(views) > 0 and fit.mesh.vertex_colors is not None:
        from ...unprojection import unproject_views

        t = time.perf_counter()
        with torch.no_grad():
            fit.mesh = unproject_views(fit.mesh, views.to(mesh.device), renderer, mode="overwrite")
        fit.seconds += time.perf_counter() - t
    return fit


def outline_scorer(term: str, scorer: ViewScorer, views: Views, cfg: CameraSearchConfig):
    """The outline term's scorer (``term``: tangency or coherence) against the MV views and its
    noise floor (``cfg.epipolar_floor`` times half the views' own error against each other), or
    (None, 0) when the input or the views have no silhouette."""
    alpha = views.images[..., 3]
    if term == "tangency":
        out = tangency.TangencyScorer(scorer.input_alpha, alpha, views.cameras)
        noise = tangency.mutual_cost(alpha, views.cameras) if cfg.epipolar_floor > 0 else 0.0
    else:
        # holes filled (a hole would carve the hull); rays across a sphere holding the mesh
        alpha = filled_alpha(alpha.float(), int(alpha.shape[1]))
        radius = 1.3 * float(scorer.mesh.vertices.detach().norm(dim=-1).max())
        out = coherence.CoherenceScorer(scorer.target_alpha.cpu(), alpha.cpu(), views.cameras, radius)
        noise = coherence.mutual_cost(alpha.cpu(), views.cameras, radius) if cfg.epipolar_floor > 0 else 0.0
    if not out.usable:
        return None, 0.0
    return out, (cfg.epipolar_floor * noise / 2 if math.isfinite(noise) else 0.0)


def search_mode(cfg: CameraSearchConfig, conv: Convention) -> str:
    """The mode ``cfg.mode`` stands for: ``auto`` is full for an output not posed like the input,
    elevation_azimuth for an absolute azimuth, else elevation."""
    if cfg.mode != "auto":
        return cfg.mode
    return "full" if not conv.input_aligned else "elevation_azimuth" if conv.azimuth_absolute else "elevation"


def render_floor(cfg: CameraSearchConfig, mode: str) -> float:
    """The multiple of the coarse grid's least render distance that floors it in ``mode``:
    ``cfg.render_floor``, or where that is None 1 in elevation_azimuth mode and 0 elsewhere (the
    floor was measured in the LGM layout; elevation mode with it: 135 against 136 of 140 within 2
    degrees, docs/fidelity.md)."""
    if cfg.render_floor is not None:
        return float(cfg.render_floor)
    return 1.0 if mode == "elevation_azimuth" else 0.0


def term_confidence(cfg: CameraSearchConfig, mode: str) -> float:
    """The multiple of each term's own confidence in its weight in ``mode``: ``cfg.term_confidence``,
    or where that is None 1 in elevation_azimuth mode and 0 (fixed weights) elsewhere (measured in
    the LGM layout only, docs/fidelity.md)."""
    if cfg.term_confidence is not None:
        return float(cfg.term_confidence)
    return 1.0 if mode == "elevation_azimuth" else 0.0


def term_weights(render_logs: np.ndarray, outline_logs: np.ndarray, ee: np.ndarray, aa: np.ndarray,
                 search_az: bool, k: float) -> tuple[float, float]:
    """Weights (render, outline) of the score's two terms from their coarse grids alone.

    ``render_logs``, ``outline_logs``: (elevations, azimuths) float64 logs of each term on the
    coarse grid (``ee``, ``aa`` its angles). Each weight is ``1 + k * c`` with ``c`` that term's
    own basin confidence (:func:`_best_basin`), the pair scaled to sum to 2: a term that alone
    tells its best basin from its second counts more than one whose basins are alike (a round
    object's outline, a plain object's colours); equal confidences, or k = 0, give (1, 1)."""
    if k <= 0:
        return 1.0, 1.0
    c_render = _best_basin(render_logs, ee, aa, search_az)[4]
    c_outline = _best_basin(outline_logs, ee, aa, search_az)[4]
    a, b = 1 + k * c_render, 1 + k * c_outline
    return 2 * a / (a + b), 2 * b / (a + b)


def search_camera(mesh: Mesh, input_image: torch.Tensor, conv: Convention, cfg: CameraSearchConfig,
                  renderer=None, views: Views | None = None) -> CameraEstimate:
    """Find the input image's camera for ``mesh`` (in the backbone's frame).

    ``views``: the backbone's MV images; with ``cfg.mv_fit_steps > 0`` a copy of the mesh is first
    fitted to their silhouettes (:mod:`.mv_fit`), with ``cfg.mv_colors`` coloured by them
    (:func:`search_proxy`), and the search renders that copy.

    Raises InputError when the input's silhouette overlaps no render of any searched camera."""
    t0 = time.perf_counter()
    has_views = views is not None and len(views) > 0
    fitting = cfg.mv_fit_steps > 0 and has_views
    scorer = ViewScorer(mesh, input_image, conv, cfg, renderer, fitting)  # checks the input first
    fit = None
    if fitting or (cfg.mv_colors and has_views):
        fit = search_proxy(mesh, views, cfg, renderer)
        scorer.mesh = fit.mesh
    mode = search_mode(cfg, conv)
    search_az = mode in ("elevation_azimuth", "full")
    el_step = cfg.elevation_step if mode == "elevation" else max(cfg.elevation_step, cfg.azimuth_step)
    elevations = np.arange(-90.0, 90.0 + 1e-9, el_step)
    azimuths = np.arange(0.0, 360.0 - 1e-9, cfg.azimuth_step) if search_az else np.zeros(1)
    fovs: list[float | None] = [None]
    if mode == "full" and conv.input_fov_y_deg is not None:
        fovs = [float(f) for f in np.linspace(cfg.fov_range[0], cfg.fov_range[1], cfg.fov_steps)]
    ee, aa = np.meshgrid(elevations, azimuths, indexing="ij")
    # auto: the coherence where both angles are searched with the convention's optics; in full mode
    # the searched field of view only approximates a recentred input's framing, which the strict
    # outline terms assume, so there the tangency, gated below, helps only where it is sure
    term = cfg.outline_term if cfg.outline_term != "auto" else (
        "coherence" if mode == "elevation_azimuth" else "tangency")
    outline, floor = (outline_scorer(term, scorer, views, cfg) if cfg.epipolar_weight > 0 and has_views
                      else (None, 0.0))
    candidates = CandidateScores(scorer, outline, cfg.epipolar_weight, floor)

    # coarse grid, per field of view; the render floor from all of it, then each grid's score
    coarse = [(fov, *candidates(ee.ravel(), aa.ravel(), 1.0, fov)[1:]) for fov in fovs]
    candidates.render_floor = render_floor(cfg, mode) * min(float(c[1].min()) for c in coarse)
    if outline is not None:
        # each term's profile over the searched fields of view: its best at each angle pair
        shape = (len(coarse),) + ee.shape
        render_logs = candidates.render_log(np.stack([c[1] for c in coarse])).reshape(shape).min(0)
        outline_logs = candidates.outline_log(np.stack([c[3] for c in coarse])).reshape(shape).min(0)
        candidates.term_weights = term_weights(render_logs, outline_logs, ee, aa, search_az,
                                               term_confidence(cfg, mode))
    best = None
    for fov, loss, iou, tan in coarse:
        grid = candidates.combine(loss, tan).reshape(ee.shape)
        if best is None or grid.min() < best[0].min():
            best = (grid, iou.reshape(ee.shape), fov, loss.reshape(ee.shape),
                    None if tan is None else tan.reshape(ee.shape))
    grid, grid_iou, fov, grid_loss, grid_tan = best
    if float(grid_iou.max()) <= 0:
        raise InputError("camera_search: the input's silhouette overlaps no render of the mesh under any searched "
                         f"camera ({candidates.evaluated} cameras, mode {mode}); is the input image of this object, "
                         "and recentred like the backbone's input?")
    # the tangency error helps choose the basin only where it alone tells the basins apart (six
    # views at two elevations: yes; LGM's four at one elevation leave it ambiguous in azimuth)
    basin_grid = grid
    if grid_tan is not None and term == "tangency" and \
            _best_basin(candidates.outline_log(grid_tan), ee, aa, search_az)[4] < cfg.epipolar_basins:
        basin_grid = candidates.combine(grid_loss, None)
    el0, az0, best_score, runner, confidence = _best_basin(basin_grid, ee, aa, search_az)

    # fine grid around the best basin
    offs = np.arange(-cfg.fine_span, cfg.fine_span + 1e-9, cfg.fine_step) if cfg.fine_span > 0 else np.zeros(1)
    fe, fa = np.meshgrid(el0 + offs, (az0 + offs) if search_az else np.array([az0]), indexing="ij")
    fe, fa = fe.ravel(), fa.ravel()
    keep = np.abs(fe) <= 90
    fe, fa = fe[keep], fa[keep]
    score, loss, _, tan = candidates(fe, fa, 1.0, fov)
    i = int(np.argmin(score))
    el0, az0, best_loss = float(fe[i]), float(fa[i]), float(loss[i])
    outline_px = None if tan is None else math.sqrt(float(tan[i])) * input_image.shape[0] / 2
    evaluated = candidates.evaluated

    # optional scale search at the found angles
    scale = 1.0
    if cfg.scale_search:
        for s in cfg.scales:
            ls, _ = scorer.score(np.array([el0]), np.array([az0]), float(s), fov)
            evaluated += 1
            if float(ls[0]) < best_loss:
                scale, best_loss = float(s), float(ls[0])

    el0, az0, scale, best_loss = _refine(scorer, el0, az0, scale, fov, search_az, cfg, best_loss)
    _, iou = scorer.score(np.array([el0]), np.array([az0]), scale, fov)
    est = CameraEstimate(el0, float((az0 + 180) % 360 - 180), scale, fov if fov is not None else conv.input_fov_y_deg,
                         best_loss, float(iou[0]), confidence, runner, time.perf_counter() - t0, evaluated + 1)
    est.metric = scorer.metric
    est.outline_px = outline_px
    est.outline_term = term if outline is not None else ""
    est.term_weights = candidates.term_weights if outline is not None else None
    if fit is not None:
        est.mv_fit = (fit.loss_start, fit.loss_best, fit.seconds)
    if runner is not None and confidence < cfg.ambiguity:
        est.notes.append(f"ambiguous: best basin elevation {est.elevation:.1f}, azimuth {est.azimuth:.1f} "
                         f"(score {best_score:.4f}) vs elevation {runner[0]:.1f}, azimuth {runner[1]:.1f} "
                         f"(score {runner[2]:.4f}); confidence {confidence:.2f} < {cfg.ambiguity}")
    if est.iou < 0.5:
        est.notes.append(f"poor fit: silhouette IoU {est.iou:.2f} at the best camera; the input camera cannot be "
                         "determined confidently (is the mesh this object, in the backbone's frame?)")
    return est


def _refine(scorer: ViewScorer, el: float, az: float, scale: float, fov, search_az: bool,
            cfg: CameraSearchConfig, start_loss: float) -> tuple[float, float, float, float]:
    """Adam on the searched angles (and log-scale when scale_search) under
    0.01 MSE(mask) + 0.01 MSE(RGB) + metric; keeps the best camera seen (grid point included)."""
    if cfg.refine_steps <= 0:
        return el, az, scale, start_loss
    dev = scorer.mesh.device
    params = {"el": torch.tensor([el], device=dev, requires_grad=True)}
    if search_az:
        params["az"] = torch.tensor([az], device=dev, requires_grad=True)
    perspective = scorer.conv.input_fov_y_deg is not None
    if cfg.scale_search and perspective:
        params["log_scale"] = torch.tensor([math.log(scale)], device=dev, requires_grad=True)
    groups = [{"params": [params["el"]] + ([params["az"]] if "az" in params else []), "lr": cfg.refine_lr}]
    if "log_scale" in params:
        groups.append({"params": [params["log_scale"]], "lr": 0.01})
    opt = torch.optim.Adam(groups)
    best = (start_loss, el, az, scale)
    for _ in range(cfg.refine_steps):
        opt.zero_grad()
        e = params["el"].clamp(-90, 90)
        a = params.get("az", torch.tensor([az], device=dev))
        s = params["log_scale"].exp() if "log_scale" in params else scale
        cams = make_cameras(scorer.conv, e, a, s, fov, scorer.res, dev)
        r = scorer.render(cams)
        metric = scorer.distance(r)[0]
        value = float(metric.detach())
        if value < best[0]:
            best = (value, float(e.detach()), float(a.detach()), float(s))
        loss = metric + 0.01 * (r[0, ..., 3] - scorer.target_alpha).square().mean() \
            + 0.01 * (r[0, ..., :3] - scorer.target_rgb).square().mean()
        if not torch.isfinite(loss):
            break
        loss.backward()
        opt.step()
    return best[1], best[2], best[3], best[0]
