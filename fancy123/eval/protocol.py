"""The paper's evaluation protocol (SPEC section 5): 24 views around the object (elevations
0, 15, 30 x 8 azimuths), white background, image metrics against ground-truth renders,
Chamfer distance / F-score on normalised meshes, normal accuracy on rendered normals, and
input-view silhouette IoU and PSNR."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..cameras import Cameras, camera_azimuth, camera_elevation  # noqa: F401 (the runner's and scripts' names)
from ..conventions import get_convention
from ..state import Mesh

WHITE = (1.0, 1.0, 1.0)


def protocol_cameras(convention: str, res: int, elevations=(0.0, 15.0, 30.0), num_azimuths: int = 8,
                     device=None, input_azimuth: float = 0.0) -> Cameras:
    """The evaluation views, in the convention's input-camera optics (the same distance and
    field of view as the input image), azimuths relative to the input view: view azimuth
    ``360 i / num_azimuths + input_azimuth`` in the backbone's frame (``input_azimuth``: the true
    input camera's, nonzero for frames with absolute azimuth, :func:`camera_azimuth`)."""
    conv = get_convention(convention)
    el = [e for e in elevations for _ in range(num_azimuths)]
    az = [360.0 * i / num_azimuths + input_azimuth for _ in elevations for i in range(num_azimuths)]
    if conv.input_fov_y_deg is None:
        return Cameras.from_orbit(el, az, conv.input_distance, res, ortho_extent=conv.ortho_extent, device=device)
    return Cameras.from_orbit(el, az, conv.input_distance, res, fov_y_deg=conv.input_fov_y_deg, device=device)


def render_views(mesh: Mesh, cameras: Cameras, renderer=None, chunk: int = 8) -> torch.Tensor:
    """RGBA renders (N, H, W, 4), colour already composited on white (``render_rgba``), in
    chunks of views to bound memory."""
    from ..render import render_rgba

    with torch.no_grad():
        return torch.cat([render_rgba(mesh, cameras[i:i + chunk], background=WHITE, renderer=renderer)
                          for i in range(0, len(cameras), chunk)])


def render_normal_views(mesh: Mesh, cameras: Cameras, renderer=None, chunk: int = 8) -> torch.Tensor:
    """World-space normal maps (N, H, W, 3), zero on background, in chunks of views."""
    from ..render import render_normals

    with torch.no_grad():
        return torch.cat([render_normals(mesh, cameras[i:i + chunk], space="world", renderer=renderer)
                          for i in range(0, len(cameras), chunk)])


def on_white(rgba: torch.Tensor, background=None) -> torch.Tensor:
    """(..., 4) RGBA -> (..., 3) RGB on white.

    ``background``: the colour the RGB is already composited on (``render_rgba``'s output: at a
    silhouette pixel of coverage a the colour is ``a c + (1 - a) background``), which is swapped
    for white: ``rgb + (1 - a)(1 - background)``; on white that is the RGB itself. None: straight
    alpha (pictures read from files), composited as ``a rgb + (1 - a)``."""
    rgb, a = rgba[..., :3], rgba[..., 3:]
    if background is None:
        return rgb * a + (1 - a)
    bg = torch.as_tensor(background, dtype=rgb.dtype, device=rgb.device)
    return (rgb + (1 - a) * (1 - bg)).clamp(0, 1)


def _metric_set(metrics: dict | None, default: dict) -> dict:
    return dict(default) if metrics is None else dict(metrics)


def _default_geometry() -> dict:
    from ..metrics.geometry import chamfer_distance, fscore
    return {"cd": chamfer_distance, "fscore": fscore}


def _default_normal() -> dict:
    from ..metrics.normals import normal_error
    return {"normal_err": normal_error}


@dataclass
class Evaluator:
    """Scores stage meshes of one object against its ground truth; GT renders are made once.

    Attributes:
        gt: the ground-truth mesh (evaluation only).
        cameras: the protocol views.
        input_image: (H, W, 4) the input picture, and ``input_camera`` its true camera;
            ``input_background``: the colour its RGB is composited on (None: straight alpha).
        image_metrics: name -> fn(pred (N,H,W,3), target (N,H,W,3)) -> float, RGB on white.
        geometry_metrics: name -> fn(pred mesh, target mesh) -> float (CPU meshes); a function
            with ``sampled = True`` also gets ``n=samples, seed=seed``. None: cd and fscore.
        normal_metrics: name -> fn(pred (N,H,W,3), target (N,H,W,3)) -> float on world-space
            normal maps (zero on background). None: normal_err.
        dataset_metrics: name -> metric with ``features(images (N,H,W,3)) -> (N, D)``: the
            per-object half of a set statistic (:meth:`dataset_features`).
    """

    gt: Mesh
    cameras: Cameras
    input_image: torch.Tensor
    input_camera: Cameras | None
    image_metrics: dict
    geometry_metrics: dict | None = None
    normal_metrics: dict | None = None
    dataset_metrics: dict = field(default_factory=dict)
    samples: int = 100_000
    seed: int = 0
    renderer: object = None
    input_background: tuple | None = WHITE
    gt_renders: torch.Tensor = field(init=False)
    _gt_normals: torch.Tensor | None = field(default=None, init=False)
    _geo_cache: dict = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        self.geometry_metrics = _metric_set(self.geometry_metrics, _default_geometry())
        self.normal_metrics = _metric_set(self.normal_metrics, _default_normal())
        self.gt_renders = render_views(self.gt, self.cameras, self.renderer)

    @property
    def gt_images(self) -> torch.Tensor:
        """(N, H, W, 3) ground-truth RGB on white."""
        return self.gt_renders[..., :3]

    def score(self, mesh: Mesh) -> tuple[dict[str, float], torch.Tensor]:
        """Metrics of ``mesh`` (all but the dataset ones) and its protocol renders (N, H, W, 4)."""
        renders = render_views(mesh, self.cameras, self.renderer)
        pred = renders[..., :3]  # already on white: compositing again would darken the edges
        out = {name: float(fn(pred, self.gt_images)) for name, fn in self.image_metrics.items()}
        out.update(self._shape_scores(mesh))
        if self.input_camera is not None:
            from ..metrics.image import psnr, silhouette_iou
            cam = self.input_camera.with_resolution(tuple(self.input_image.shape[:2]))
            view = render_views(mesh, cam, self.renderer)
            inp = self.input_image.to(view.device)[None]
            out["input_iou"] = float(silhouette_iou(view[..., 3], inp[..., 3]))
            out["input_psnr"] = float(psnr(view[..., :3], on_white(inp, self.input_background)))
        return out, renders

    def dataset_features(self, renders: torch.Tensor | None) -> dict[str, np.ndarray]:
        """Per dataset metric, the (N, D) features of ``renders`` (a stage's protocol renders
        from :meth:`score`), or of the ground truth when ``renders`` is None."""
        images = self.gt_images if renders is None else renders[..., :3]
        return {name: np.asarray(torch.as_tensor(fn.features(images)).float().cpu().numpy())
                for name, fn in self.dataset_metrics.items()}

    def _shape_scores(self, mesh: Mesh) -> dict[str, float]:
        """Geometry and normal metrics, once per distinct geometry (appearance-only stages keep
        it), keyed by the bytes of the vertices and faces."""
        if not self.geometry_metrics and not self.normal_metrics:
            return {}
        from ..metrics.geometry import geometry_digest

        key = geometry_digest(mesh)
        if key not in self._geo_cache:
            scores = {}
            if self.geometry_metrics:
                pred, gt = mesh.to("cpu"), self.gt.to("cpu")
                for name, fn in self.geometry_metrics.items():
                    kw = {"n": self.samples, "seed": self.seed} if getattr(fn, "sampled", False) else {}
                    scores[name] = float(fn(pred, gt, **kw))
            if self.normal_metrics:
                if self._gt_normals is None:
                    self._gt_normals = render_normal_views(self.gt, self.cameras, self.renderer)
                normals = render_normal_views(mesh, self.cameras, self.renderer)
                for name, fn in self.normal_metrics.items():
                    scores[name] = float(fn(normals, self._gt_normals))
            self._geo_cache[key] = scores
        return dict(self._geo_cache[key])
