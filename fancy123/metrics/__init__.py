"""Evaluation metrics. Each module has a ``METRICS`` dict name -> callable; each callable has a
``kind`` attribute: "image" (pred, target images), "geometry" (pred, target meshes), "normal"
(pred, target normal maps) or "dataset" (an image-set statistic: ``features(images)`` per object,
``from_features(pred, target)`` over the pooled features); optional ``weight_files()`` lists the
network files it reads (they are part of the evaluation cache key)."""
from . import geometry, image, lpips, normals, optional
from .geometry import chamfer_distance, fscore, geometry_metrics  # noqa: F401
from .image import psnr, silhouette_iou, ssim  # noqa: F401
from .lpips import LPIPS, get_lpips, lpips_metric  # noqa: F401
from .normals import normal_error  # noqa: F401
from .optional import clip_similarity, fid, fid_from_features, frechet_distance  # noqa: F401

METRICS = {**image.METRICS, **lpips.METRICS, **geometry.METRICS, **normals.METRICS, **optional.METRICS}
