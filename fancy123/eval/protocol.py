"""The paper's evaluation protocol (SPEC section 5): 24 views around the object (elevations
0, 15, 30 x 8 azimuths), white background, image metrics against ground-truth renders,
Chamfer distance / F-score on normalised meshes, and input-view silhouette IoU and PSNR."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..cameras import Cameras
from ..conventions import get_convention
from ..state import Mesh

WHITE = (1.0, 1.0, 1.0)


def protocol_cameras(convention: str, res: int, elevations=(0.0, 15.0, 30.0), num_azimuths: int = 8,
                     device=None) -> Cameras:
    """The evaluation views, in the convention's input-camera optics (the same distance and
    field of view as the input image), azimuth 0 = the input view."""
    conv = get_convention(convention)
    el = [e for e in elevations for _ in range(num_azimuths)]
    az = [360.0 * i / num_azimuths for _ in elevations for i in range(num_azimuths)]
    if conv.input_fov_y_deg is None:
        return Cameras.from_orbit(el, az, conv.input_distance, res, ortho_extent=conv.ortho_extent, device=device)
    return Cameras.from_orbit(el, az, conv.input_distance, res, fov_y_deg=conv.input_fov_y_deg, device=device)


def render_views(mesh: Mesh, cameras: Cameras, renderer=None, chunk: int = 8) -> torch.Tensor:
    """RGBA renders (N, H, W, 4) on white, in chunks of views to bound memory."""
    from ..render import render_rgba

    with torch.no_grad():
        return torch.cat([render_rgba(mesh, cameras[i:i + chunk], background=WHITE, renderer=renderer)
                          for i in range(0, len(cameras), chunk)])


def composite_white(rgba: torch.Tensor) -> torch.Tensor:
    """(..., 4) straight-alpha RGBA -> (..., 3) RGB on white."""
    return rgba[..., :3] * rgba[..., 3:] + (1 - rgba[..., 3:])


@dataclass
class Evaluator:
    """Scores stage meshes of one object against its ground truth; GT renders are made once.

    Attributes:
        gt: the ground-truth mesh (evaluation only).
        cameras: the protocol views.
        input_image: (H, W, 4) the input picture, and ``input_camera`` its true camera.
        image_metrics: name -> fn(pred (N,H,W,3), target (N,H,W,3)) -> float.
        geometry: whether to compute Chamfer distance and F-score.
    """

    gt: Mesh
    cameras: Cameras
    input_image: torch.Tensor
    input_camera: Cameras | None
    image_metrics: dict
    geometry: bool = True
    samples: int = 100_000
    fscore_threshold: float = 0.2
    seed: int = 0
    renderer: object = None
    gt_renders: torch.Tensor = field(init=False)
    _geo_cache: dict = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        self.gt_renders = render_views(self.gt, self.cameras, self.renderer)

    def score(self, mesh: Mesh) -> tuple[dict[str, float], torch.Tensor]:
        """Metrics of ``mesh`` and its protocol renders (N, H, W, 4)."""
        renders = render_views(mesh, self.cameras, self.renderer)
        pred, target = composite_white(renders), composite_white(self.gt_renders)
        out = {name: float(fn(pred, target)) for name, fn in self.image_metrics.items()}
        if self.geometry:
            out.update(self._geometry(mesh))
        if self.input_camera is not None:
            from ..metrics.image import psnr, silhouette_iou
            cam = self.input_camera.with_resolution(tuple(self.input_image.shape[:2]))
            view = render_views(mesh, cam, self.renderer)
            inp = self.input_image.to(view.device)[None]
            out["input_iou"] = float(silhouette_iou(view[..., 3], inp[..., 3]))
            out["input_psnr"] = float(psnr(composite_white(view), composite_white(inp)))
        return out, renders

    def _geometry(self, mesh: Mesh) -> dict[str, float]:
        # Appearance-only stages keep the geometry: sample and search once per distinct geometry.
        key = (mesh.num_vertices, mesh.num_faces, float(mesh.vertices.double().sum()), float(mesh.vertices[0].sum()))
        if key not in self._geo_cache:
            from ..metrics.geometry import geometry_metrics
            self._geo_cache[key] = geometry_metrics(mesh.to("cpu"), self.gt.to("cpu"), threshold=self.fscore_threshold,
                                                    n=self.samples, seed=self.seed)
        return dict(self._geo_cache[key])
