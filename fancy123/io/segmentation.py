"""Background removal of the input picture with a local ONNX segmentation model, run by
onnxruntime. Nothing is downloaded: the model is a configured file
(``input_background_model=PATH``) or rembg's cached one (``$U2NET_HOME/u2net.onnx``, by default
``~/.u2net/u2net.onnx``); without either the run stops before the backbone and says where to
put it.

``input_background_removal=rembg`` means a model in rembg's u2net format: one RGB input
(1, 3, S, S) normalised with the ImageNet mean and std, whose first output's first channel
(1, 1, S, S) is the foreground probability.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from ..errors import InputError

MODELS = {"rembg": "u2net.onnx"}  # input_background_removal -> file name in rembg's cache
MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
DEFAULT_SIDE = 320  # u2net's input size, when the model leaves it open


def rembg_cache() -> Path:
    """rembg's model folder: ``$U2NET_HOME``, else ``~/.u2net``."""
    return Path(os.environ.get("U2NET_HOME") or Path.home() / ".u2net")


def model_path(method: str, explicit: str | None = None) -> Path:
    """The model file for ``method``: ``explicit`` when set, else rembg's cached file.
    InputError (where to put the model) when there is none."""
    if method not in MODELS:
        raise InputError(f"input_background_removal={method}: must be one of {', '.join(MODELS)}")
    if explicit:
        p = Path(explicit)
        if not p.is_file():
            raise InputError(f"input_background_model={explicit}: file not found")
        return p
    cached = rembg_cache() / MODELS[method]
    if not cached.is_file():
        raise InputError(f"input_background_removal={method} needs the model file {cached} (nothing is "
                         f"downloaded at run time): put {MODELS[method]} there (or set U2NET_HOME), or set "
                         f"input_background_model=PATH to an ONNX segmentation model")
    return cached


_sessions: dict[str, object] = {}


def _session(path: Path):
    import onnxruntime as ort
    key = str(path.resolve())
    if key not in _sessions:
        try:
            _sessions[key] = ort.InferenceSession(key, providers=["CPUExecutionProvider"])
        except Exception as exc:  # not an ONNX file, unsupported operators, ...
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"{path}: cannot load the background-removal model ({first})") from None
    return _sessions[key]


def foreground_probability(rgb: Image.Image, path: Path) -> np.ndarray:
    """(H, W) float32 in [0, 1] from the model at ``path`` for an RGB picture."""
    sess = _session(path)
    inp = sess.get_inputs()[0]
    dims = list(inp.shape)
    side = dims[2] if len(dims) == 4 and isinstance(dims[2], int) and dims[2] > 0 else DEFAULT_SIDE
    x = np.asarray(rgb.resize((side, side), Image.LANCZOS), np.float32)
    x = (x / max(float(x.max()), 1e-6) - MEAN) / STD
    try:
        out = sess.run(None, {inp.name: x.transpose(2, 0, 1)[None].astype(np.float32)})[0]
    except Exception as exc:
        raise InputError(f"{path}: the background-removal model failed on the picture "
                         f"({str(exc).strip().splitlines()[0]})") from None
    pred = np.asarray(out, np.float32).reshape(-1, *np.asarray(out).shape[-2:])[0]
    if not np.isfinite(pred).all():
        raise InputError(f"{path}: the background-removal model gave non-finite values")
    lo, hi = float(pred.min()), float(pred.max())
    pred = (pred - lo) / (hi - lo) if hi > lo else np.zeros_like(pred)
    mask = Image.fromarray((pred * 255 + 0.5).astype(np.uint8)).resize(rgb.size, Image.LANCZOS)
    return np.asarray(mask, np.float32) / 255.0


def segment(rgb: Image.Image, method: str, source: str, explicit: str | None = None) -> Image.Image:
    """An RGB picture as RGBA (uint8) whose alpha is the model's foreground mask."""
    path = model_path(method, explicit)
    alpha = foreground_probability(rgb, path)
    if not (alpha > 0.5).any():
        raise InputError(f"{source}: background removal ({path.name}) found no foreground")
    out = rgb.copy()
    out.putalpha(Image.fromarray((alpha * 255 + 0.5).astype(np.uint8)))
    return out
