"""Input pictures and multiview (MV) grid images.

Images in memory are float tensors in [0, 1], (H, W, C) with row 0 at the top; RGBA is
straight (not premultiplied) alpha.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from ..conventions import Convention
from ..state import InputError
from .atomic import atomic_write


def read_image(path: str | os.PathLike) -> torch.Tensor:
    """(H, W, 3 or 4) float in [0, 1]; InputError for a missing or unreadable file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: image not found")
    try:
        with Image.open(path) as im:
            im.load()
            has_alpha = im.mode in ("RGBA", "LA") or (im.mode == "P" and "transparency" in im.info)
            arr = np.asarray(im.convert("RGBA" if has_alpha else "RGB"), dtype=np.float32) / 255.0
    except Exception as exc:
        raise InputError(f"{path}: cannot read image ({exc})") from None
    return torch.from_numpy(arr.copy())


def save_image(image: torch.Tensor, path: str | os.PathLike) -> Path:
    """Write (H, W, 3|4) float [0, 1] as PNG, atomically."""
    arr = (image.detach().clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
    with atomic_write(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG")
    return Path(path)


def remove_background(rgb: torch.Tensor, model: str | None, source: str) -> torch.Tensor:
    """RGB (H, W, 3) -> RGBA with a background-removal model; only when one is configured."""
    if not model:
        raise InputError(f"{source}: the image has no alpha channel. Give an RGBA PNG with a transparent "
                         f"background, or set input_background_removal=rembg (pip install rembg, with its "
                         f"u2net model in ~/.u2net)")
    if model != "rembg":
        raise InputError(f"{source}: unknown background-removal model {model!r} (supported: rembg)")
    try:
        import rembg  # optional; runs its ONNX model through onnxruntime
    except ImportError:
        raise InputError(f"{source}: input_background_removal=rembg needs `pip install rembg`") from None
    arr = (rgb.numpy() * 255 + 0.5).astype(np.uint8)
    try:
        out = rembg.remove(Image.fromarray(arr))
    except Exception as exc:  # the model file is missing offline, for example
        raise InputError(f"{source}: background removal failed ({exc})") from None
    return torch.from_numpy(np.asarray(out.convert("RGBA"), dtype=np.float32) / 255.0)


def recenter(rgba: torch.Tensor, foreground_ratio: float = 0.85, res: int = 512, source: str = "image") -> torch.Tensor:
    """Crop a square around the alpha bounding box so the object spans ``foreground_ratio`` of
    the side, and resize to ``res`` (as InstantMesh/TripoSR preprocess their input).

    rgba: (H, W, 4) float. Returns (res, res, 4); outside the original image is transparent."""
    alpha = rgba[..., 3]
    ys, xs = torch.nonzero(alpha > 0.5, as_tuple=True)
    if ys.numel() == 0:
        raise InputError(f"{source}: the alpha channel is empty (no foreground pixel)")
    y0, y1, x0, x1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
    side = max(y1 - y0, x1 - x0) / foreground_ratio
    cy, cx = (y0 + y1) / 2, (x0 + x1) / 2
    # Sample the square [cx - side/2, cx + side/2] with bilinear interpolation (zeros outside).
    h, w = alpha.shape
    t = (torch.arange(res, dtype=torch.float32) + 0.5) / res - 0.5
    gx = (cx + t * side) / w * 2 - 1
    gy = (cy + t * side) / h * 2 - 1
    grid = torch.stack(torch.meshgrid(gx, gy, indexing="xy"), -1)[None]
    premul = torch.cat([rgba[..., :3] * rgba[..., 3:], rgba[..., 3:]], -1).permute(2, 0, 1)[None]
    out = F.grid_sample(premul, grid, mode="bilinear", padding_mode="zeros", align_corners=False)[0].permute(1, 2, 0)
    a = out[..., 3:]
    return torch.cat([torch.where(a > 1e-6, out[..., :3] / a.clamp_min(1e-6), 0.0), a], -1).clamp(0, 1)


def load_input_image(path: str | os.PathLike, res: int = 512, foreground_ratio: float = 0.85,
                     background_removal: str | None = None, recentre: bool = True) -> torch.Tensor:
    """The user's picture as (res, res, 4) RGBA, recentred like the backbones do."""
    img = read_image(path)
    if img.shape[-1] == 3:
        img = remove_background(img, background_removal, str(path))
    if not torch.isfinite(img).all():
        raise InputError(f"{path}: image has non-finite values")
    return recenter(img, foreground_ratio, res, str(path)) if recentre else img


def split_grid(image: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
    """(rows*h, cols*w, C) -> (rows*cols, h, w, C), tiles row-major."""
    H, W, C = image.shape
    h, w = H // rows, W // cols
    return image.reshape(rows, h, cols, w, C).permute(0, 2, 1, 3, 4).reshape(rows * cols, h, w, C)


def merge_grid(tiles: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
    """(rows*cols, h, w, C) -> (rows*h, cols*w, C), tiles row-major (inverse of split_grid)."""
    n, h, w, C = tiles.shape
    if n != rows * cols:
        raise ValueError(f"{n} tiles do not fill a {rows} x {cols} grid")
    return tiles.reshape(rows, cols, h, w, C).permute(0, 2, 1, 3, 4).reshape(rows * h, cols * w, C)


def alpha_from_background(rgb: torch.Tensor, background: tuple[float, float, float],
                          low: float = 0.02, high: float = 0.08) -> torch.Tensor:
    """Alpha for an image composited on a flat background (Zero123++ / CRM write no alpha).

    rgb: (..., 3). Alpha ramps from 0 to 1 as the largest channel difference from the
    background goes from ``low`` to ``high``; colours are left as they are."""
    diff = (rgb - rgb.new_tensor(background)).abs().amax(-1)
    return ((diff - low) / (high - low)).clamp(0, 1)


def load_mv_views(path: str | os.PathLike, conv: Convention) -> torch.Tensor:
    """MV images as (N, res, res, 4) for ``conv``, from a grid PNG laid out as the backbone
    writes it, or a folder of per-view PNGs ``0.png, 1.png, ...`` in the convention's order."""
    path = Path(path)
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() == ".png"), key=lambda p: (len(p.stem), p.stem))
        if len(files) != conv.num_views:
            raise InputError(f"{path}: holds {len(files)} view images but convention {conv.name!r} has "
                             f"{conv.num_views} views")
        tiles = [read_image(f) for f in files]
        sizes = {tuple(t.shape[:2]) for t in tiles}
        if len(sizes) != 1:
            raise InputError(f"{path}: view images have different sizes {sorted(sizes)}")
        tiles = torch.stack([_with_alpha(t, conv) for t in tiles])
    else:
        if conv.grid is None:
            raise InputError(f"convention {conv.name!r} has no saved grid layout; give a folder of "
                             f"{conv.num_views} PNGs instead of {path}")
        img = read_image(path)
        rows, cols = conv.grid
        if img.shape[0] % rows or img.shape[1] % cols or img.shape[0] // rows != img.shape[1] // cols:
            want = f"{cols * conv.view_res} wide x {rows * conv.view_res} high"
            raise InputError(f"{path}: MV grid is {img.shape[1]} wide x {img.shape[0]} high; convention "
                             f"{conv.name!r} expects {rows} rows x {cols} columns of square tiles ({want})")
        tiles = split_grid(_with_alpha(img, conv), rows, cols)
    if tiles.shape[1] != tiles.shape[2]:
        raise InputError(f"{path}: view images must be square, got {tiles.shape[2]} x {tiles.shape[1]}")
    return tiles


def _with_alpha(img: torch.Tensor, conv: Convention) -> torch.Tensor:
    if img.shape[-1] == 4:
        return img
    return torch.cat([img, alpha_from_background(img, conv.background)[..., None]], -1)
