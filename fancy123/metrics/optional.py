"""Metrics whose networks cannot be fetched here: FID and CLIP similarity.

Both look for their weights locally (an explicit path, else ``fancy123.paths.weights_dir()``)
and never download; without weights they raise ``FileNotFoundError`` saying which file to put
where. The Fréchet distance itself (:func:`fit_gaussian`, :func:`frechet_distance`) is plain
numpy/scipy and always available.

FID extractor: NVIDIA's TorchScript Inception-v3 ``inception-2015-12-05.pt`` (the file used by
StyleGAN2-ADA/3, clean-fid and torch-fidelity; a port of the TF FID graph). TorchScript loads
without torchvision. pytorch-fid's ``pt_inception-2015-12-05-6726825d.pth`` is a bare state dict
for a torchvision-based architecture, which this project cannot use (no torchvision), so it is
reported as unsupported rather than silently ignored.

CLIP: a Hugging Face CLIP model folder (``config.json`` + weights) loaded with ``transformers``
in offline mode, when that package is installed.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy import linalg

from .. import paths

INCEPTION_FILE = "inception-2015-12-05.pt"
PYTORCH_FID_FILE = "pt_inception-2015-12-05-6726825d.pth"
CLIP_DIR = "clip"  # a Hugging Face CLIP folder, e.g. a copy of openai/clip-vit-base-patch32

_OFFLINE_ENV = ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE", "HF_DATASETS_OFFLINE")


def _weights_root() -> Path:
    return paths.weights_dir() or (paths.REPO_ROOT.parent / "shared" / "weights")


def _not_found(what: str) -> FileNotFoundError:
    return FileNotFoundError(f"weights not found: put {what} at {_weights_root()} (or set FANCY123_WEIGHTS_DIR)")


# ----------------------------------------------------------------------------- Fréchet distance

def fit_gaussian(features: np.ndarray | torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and unbiased covariance (D, D), float64, of (N, D) features (N >= 2)."""
    x = features.detach().cpu().double().numpy() if isinstance(features, torch.Tensor) else np.asarray(features, np.float64)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"need (N >= 2, D) features to fit a Gaussian, got {x.shape}")
    return x.mean(0), np.cov(x, rowvar=False)


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray,
                     eps: float = 1e-6) -> float:
    """Fréchet distance between N(mu1, sigma1) and N(mu2, sigma2)::

        |mu1 - mu2|^2 + tr(sigma1 + sigma2 - 2 (sigma1 sigma2)^(1/2))

    When the product is singular (fewer samples than dimensions) ``eps * I`` is added to both
    covariances before the square root; tiny imaginary parts from rounding are dropped.
    """
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    s1, s2 = np.atleast_2d(np.asarray(sigma1, np.float64)), np.atleast_2d(np.asarray(sigma2, np.float64))
    if mu1.shape != mu2.shape or s1.shape != s2.shape or s1.shape != (mu1.size, mu1.size):
        raise ValueError(f"mismatched Gaussians: means {mu1.shape}/{mu2.shape}, covariances {s1.shape}/{s2.shape}")
    diff = mu1 - mu2
    covmean = linalg.sqrtm(s1 @ s2)
    if not np.isfinite(covmean).all():
        offset = np.eye(s1.shape[0]) * eps
        covmean = linalg.sqrtm((s1 + offset) @ (s2 + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            raise ValueError(f"sqrtm has a large imaginary part ({np.abs(covmean.imag).max():.3g})")
        covmean = covmean.real
    return float(diff @ diff + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))


def fid_from_features(feat1: np.ndarray | torch.Tensor, feat2: np.ndarray | torch.Tensor) -> float:
    """FID between two (N, D) feature sets (Gaussian fit of each, then the Fréchet distance)."""
    return frechet_distance(*fit_gaussian(feat1), *fit_gaussian(feat2))


# ----------------------------------------------------------------------------- Inception features

def resolve_inception(weights_path: str | os.PathLike | None = None) -> Path:
    """The TorchScript Inception file: ``weights_path`` or ``weights_dir()/inception-2015-12-05.pt``."""
    found = paths.weight_file(INCEPTION_FILE, weights_path)
    if found is not None:
        return found
    root = paths.weights_dir()
    if root is not None and (root / PYTORCH_FID_FILE).is_file():
        raise FileNotFoundError(
            f"weights not found: {root / PYTORCH_FID_FILE} is pytorch-fid's state dict, which needs torchvision's "
            f"Inception-v3 (unsupported here); put NVIDIA's TorchScript {INCEPTION_FILE} at {root} instead")
    raise _not_found(f"{INCEPTION_FILE} (NVIDIA's TorchScript Inception-v3 for FID)")


_INCEPTION: dict[tuple[str, str], torch.jit.ScriptModule] = {}


def inception_features(images: torch.Tensor, weights_path: str | os.PathLike | None = None,
                       batch: int = 32) -> torch.Tensor:
    """2048-d pool features of (N, H, W, 3) [0, 1] RGB images -> (N, 2048) float32 (on CPU).

    The TorchScript network takes uint8-valued NCHW images of any size and resizes them to
    299 x 299 itself, as the reference TF FID code does.
    """
    path = resolve_inception(weights_path)
    key = (str(path), str(images.device))
    net = _INCEPTION.get(key)
    if net is None:
        net = torch.jit.load(str(path), map_location=images.device).eval()
        _INCEPTION[key] = net
    out = []
    with torch.no_grad():
        for i in range(0, images.shape[0], batch):
            x = (images[i:i + batch].clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 3, 1, 2)
            out.append(net(x, return_features=True).float().cpu())
    return torch.cat(out, 0)


def fid(pred: torch.Tensor, target: torch.Tensor, weights_path: str | os.PathLike | None = None) -> float:
    """FID between two image SETS (N, H, W, 3) in [0, 1] (a set-level metric: pool all views of
    all objects before calling it; a handful of images gives a biased, noisy value)."""
    return fid_from_features(inception_features(pred, weights_path), inception_features(target, weights_path))


# ----------------------------------------------------------------------------- CLIP similarity

_CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
_CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
_CLIP: dict[tuple[str, str], object] = {}


def resolve_clip(weights_path: str | os.PathLike | None = None) -> Path:
    """A Hugging Face CLIP folder: ``weights_path`` or ``weights_dir()/clip`` (must hold config.json)."""
    if weights_path is not None:
        p = Path(weights_path)
        if not (p / "config.json").is_file():
            raise FileNotFoundError(f"weights not found: {p} is not a CLIP model folder (no config.json)")
        return p
    root = paths.weights_dir()
    if root is None or not (root / CLIP_DIR / "config.json").is_file():
        raise _not_found(f"a Hugging Face CLIP model folder named '{CLIP_DIR}' (config.json + weights)")
    return root / CLIP_DIR


def _clip_model(path: Path, device: torch.device):
    key = (str(path), str(device))
    if key not in _CLIP:
        for var in _OFFLINE_ENV:  # never reach the network (read when transformers is imported)
            os.environ.setdefault(var, "1")
        try:
            from transformers import CLIPModel
        except ImportError:
            raise ImportError("CLIP similarity needs the 'transformers' package (pip install transformers); "
                              f"weights found at {path}") from None
        _CLIP[key] = CLIPModel.from_pretrained(str(path), local_files_only=True).to(device).eval()
    return _CLIP[key]


def clip_image_embeddings(images: torch.Tensor, weights_path: str | os.PathLike | None = None,
                          batch: int = 16) -> torch.Tensor:
    """Unit CLIP image embeddings (N, D) of (N, H, W, 3) [0, 1] RGB images.

    Preprocessing as CLIP's: bicubic resize of the short side to the model size, centre crop,
    normalise with CLIP's mean/std.
    """
    model = _clip_model(resolve_clip(weights_path), images.device)
    size = int(model.config.vision_config.image_size)
    mean = torch.tensor(_CLIP_MEAN, device=images.device).view(1, 3, 1, 1)
    std = torch.tensor(_CLIP_STD, device=images.device).view(1, 3, 1, 1)
    out = []
    with torch.no_grad():
        for i in range(0, images.shape[0], batch):
            x = images[i:i + batch].permute(0, 3, 1, 2).float()
            h, w = x.shape[-2:]
            s = size / min(h, w)
            x = F.interpolate(x, size=(max(size, round(h * s)), max(size, round(w * s))), mode="bicubic",
                              align_corners=False, antialias=True).clamp(0, 1)
            top, left = (x.shape[-2] - size) // 2, (x.shape[-1] - size) // 2
            x = x[..., top:top + size, left:left + size]
            emb = model.get_image_features(pixel_values=(x - mean) / std)
            out.append(F.normalize(emb.float(), dim=-1))
    return torch.cat(out, 0)


def clip_similarity(pred: torch.Tensor, target: torch.Tensor, weights_path: str | os.PathLike | None = None) -> float:
    """Mean over views of the cosine similarity of CLIP image embeddings; (N, H, W, 3) [0, 1]."""
    a = clip_image_embeddings(pred, weights_path)
    b = clip_image_embeddings(target, weights_path)
    return float((a * b).sum(-1).mean())


def fid_weight_files() -> list[Path]:
    """The Inception file FID reads (FileNotFoundError, saying where to put it, when absent)."""
    return [resolve_inception()]


def clip_weight_files() -> list[Path]:
    """The files of the CLIP model folder (FileNotFoundError when absent)."""
    return sorted(p for p in resolve_clip().rglob("*") if p.is_file())


# FID is a statistic of a whole image set: evaluation pools every view of every object per
# stage (``features``) and fits the Gaussians once over the pool (``from_features``).
fid.kind = "dataset"
fid.features = inception_features
fid.from_features = fid_from_features
fid.weight_files = fid_weight_files
clip_similarity.kind = "image"
clip_similarity.weight_files = clip_weight_files

METRICS = {"fid": fid, "clip": clip_similarity}
