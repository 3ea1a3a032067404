"""Built-in metrics (imported lazily: LPIPS and friends load weights on first use)."""
import importlib

from ..hookspecs import hookimpl

# name -> (module, function, kind, description)
_METRICS = {
    "psnr": ("fancy123.metrics.image", "psnr", "image", "peak signal-to-noise ratio (dB), mean over views"),
    "ssim": ("fancy123.metrics.image", "ssim", "image", "structural similarity (kornia, window 11)"),
    "lpips": ("fancy123.metrics.lpips", "lpips_alex", "image", "LPIPS (AlexNet), lower is better"),
    "lpips_vgg": ("fancy123.metrics.lpips", "lpips_vgg", "image", "LPIPS (VGG16), lower is better"),
    "cd": ("fancy123.metrics.geometry", "chamfer_distance", "geometry", "Chamfer distance in [-1, 1]"),
    "fscore": ("fancy123.metrics.geometry", "fscore", "geometry", "F-score at threshold 0.2 in [-1, 1]"),
    "fid": ("fancy123.metrics.optional", "fid", "image", "Frechet Inception distance (needs Inception weights)"),
    "clip": ("fancy123.metrics.optional", "clip_similarity", "image", "CLIP similarity (needs CLIP weights)"),
}


def _lazy(module: str, attr: str, kind: str):
    def metric(*args, **kwargs):
        return getattr(importlib.import_module(module), attr)(*args, **kwargs)
    metric.kind = kind
    metric.__name__ = attr
    return metric


@hookimpl
def fancy123_register_metrics(register):
    for name, (module, attr, kind, description) in _METRICS.items():
        register(name, _lazy(module, attr, kind), description)
