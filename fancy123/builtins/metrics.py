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
    "normal_err": ("fancy123.metrics.normals", "normal_error", "normal",
                   "mean angle (degrees) between rendered normals of result and ground truth, lower is better"),
    "fid": ("fancy123.metrics.optional", "fid", "dataset",
            "Frechet Inception distance over all views of all objects (needs Inception weights)"),
    "clip": ("fancy123.metrics.optional", "clip_similarity", "image", "CLIP similarity (needs CLIP weights)"),
}


class _LazyMetric:
    """A metric whose module is imported on first use; ``kind`` is known without importing it,
    any other attribute (``features``, ``weight_files``, ``sampled``...) is the function's."""

    def __init__(self, module: str, attr: str, kind: str):
        self.module, self.attr, self.kind, self.__name__ = module, attr, kind, attr

    def _target(self):
        return getattr(importlib.import_module(self.module), self.attr)

    def __call__(self, *args, **kwargs):
        return self._target()(*args, **kwargs)

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("module", "attr", "kind"):  # not set yet (copy, unpickle)
            raise AttributeError(name)
        return getattr(self._target(), name)

    def __repr__(self) -> str:
        return f"<metric {self.module}.{self.attr} ({self.kind})>"


@hookimpl
def fancy123_register_metrics(register):
    for name, (module, attr, kind, description) in _METRICS.items():
        register(name, _LazyMetric(module, attr, kind), description)
