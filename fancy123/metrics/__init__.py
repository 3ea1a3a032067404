"""Evaluation metrics. Each module has a ``METRICS`` dict name -> callable; each callable has a
``kind`` attribute: "image" (pred, target images) or "geometry" (pred, target meshes)."""
from . import geometry, image, lpips, optional
from .geometry import chamfer_distance, fscore, geometry_metrics  # noqa: F401
from .image import psnr, silhouette_iou, ssim  # noqa: F401
from .lpips import LPIPS, get_lpips, lpips_metric  # noqa: F401
from .optional import clip_similarity, fid, fid_from_features, frechet_distance  # noqa: F401

METRICS = {**image.METRICS, **lpips.METRICS, **geometry.METRICS, **optional.METRICS}
