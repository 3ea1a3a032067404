"""Input pictures and multiview (MV) grid images.

Images in memory are float tensors in [0, 1], (H, W, C) with row 0 at the top; RGBA is
straight (not premultiplied) alpha.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from ..conventions import Convention
from ..state import InputError
from .atomic import atomic_write

log = logging.getLogger(__name__)

MIN_TILE_PX = 16  # smallest MV tile side accepted (the settings' view sizes have the same floor)
# The border of a tile composited on the convention's background: a pixel is background when
# no channel differs by more than BACKGROUND_TOL; below BORDER_REFUSE of the border that is
# the wrong convention (refused), below BORDER_WARN it may be (a warning).
BACKGROUND_TOL = 0.08
BORDER_REFUSE = 0.5
BORDER_WARN = 0.9


def open_image(path: str | os.PathLike) -> Image.Image:
    """The decoded picture as a PIL image in RGB or RGBA (uint8); InputError for a missing or
    unreadable file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: image not found")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not an image")
    try:
        with Image.open(path) as im:
            im.load()
            has_alpha = im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info)
            return im.convert("RGBA" if has_alpha else "RGB")
    except Exception as exc:
        raise InputError(f"{path}: cannot read image ({type(exc).__name__}: {exc})") from None


def to_tensor(im: Image.Image) -> torch.Tensor:
    """A uint8 PIL image as (H, W, C) float32 in [0, 1]."""
    return torch.from_numpy(np.asarray(im, dtype=np.uint8).copy()).to(torch.float32).div_(255.0)


def read_image(path: str | os.PathLike) -> torch.Tensor:
    """(H, W, 3 or 4) float in [0, 1]; InputError for a missing or unreadable file."""
    return to_tensor(open_image(path))


def save_image(image: torch.Tensor, path: str | os.PathLike) -> Path:
    """Write (H, W, 3|4) float [0, 1] as PNG, atomically."""
    arr = (image.detach().clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
    with atomic_write(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG")
    return Path(path)


def remove_background(rgb: Image.Image, model: str | None, source: str, model_file: str | None = None) -> Image.Image:
    """RGB -> RGBA with a background-removal model (:mod:`fancy123.io.segmentation`); only
    when one is configured, and never downloading one."""
    if not model:
        raise InputError(f"{source}: the image has no alpha channel. Give an RGBA PNG with a transparent "
                         f"background, or set input_background_removal=rembg (with its u2net.onnx model "
                         f"in ~/.u2net, or input_background_model=PATH)")
    from .segmentation import segment
    return segment(rgb, model, source, model_file)


# A picture is reduced in integer steps until the object spans at most this many times the
# pixels it gets in the recentred image (the bilinear resampling of recenter then has 2x
# oversampling at least). Decoding stays uint8 until then: no full-size float copy.
OVERSAMPLING = 2


def shrink_for(im: Image.Image, res: int, foreground_ratio: float,
               source: str) -> tuple[Image.Image, tuple[float, float, float, float]]:
    """Crop ``im`` (uint8 RGBA) to the square :func:`recenter` will sample and reduce it by the
    largest integer factor that keeps :data:`OVERSAMPLING`. Returns the image and the alpha
    bounding box (y0, y1, x0, x1) measured at full size, in the returned image's pixels (so
    the recentring does not move by the reduction's rounding); InputError for an empty alpha."""
    bbox = im.getchannel("A").point(lambda a: 255 if a > 127 else 0).getbbox()
    if bbox is None:
        raise InputError(f"{source}: the alpha channel is empty (no foreground pixel)")
    x0, y0, x1, y1 = bbox
    side = max(x1 - x0, y1 - y0) / foreground_ratio
    cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, side / 2 + 2
    box = (max(0, int(cx - half)), max(0, int(cy - half)), min(im.width, int(cx + half) + 1),
           min(im.height, int(cy + half) + 1))
    if box != (0, 0, im.width, im.height):
        im = im.crop(box)
    factor = max(1, int(side // (OVERSAMPLING * res)))
    if factor >= 2:
        im = im.reduce(factor)
    bx, by = box[0], box[1]
    return im, ((y0 - by) / factor, (y1 - by) / factor, (x0 - bx) / factor, (x1 - bx) / factor)


def load_input_image(path: str | os.PathLike, res: int = 512, foreground_ratio: float = 0.85,
                     background_removal: str | None = None, recentre: bool = True,
                     background_model: str | None = None) -> torch.Tensor:
    """The user's picture as (res, res, 4) RGBA, recentred like the backbones do.

    Large pictures are cropped and reduced while still uint8 (:func:`shrink_for`)."""
    im = open_image(path)
    if im.mode == "RGB":
        im = remove_background(im, background_removal, str(path), background_model)
    if not recentre:
        return to_tensor(im)
    small, bbox = shrink_for(im, res, foreground_ratio, str(path))
    return recenter(to_tensor(small), foreground_ratio, res, str(path), bbox=bbox)


def recenter(rgba: torch.Tensor, foreground_ratio: float = 0.85, res: int = 512, source: str = "image",
             bbox: tuple[float, float, float, float] | None = None) -> torch.Tensor:
    """Crop a square around the alpha bounding box so the object spans ``foreground_ratio`` of
    the side, and resize to ``res`` (as InstantMesh/TripoSR preprocess their input).

    rgba: (H, W, 4) float. bbox: (y0, y1, x0, x1) in pixels, when already known (else that of
    alpha > 0.5). Returns (res, res, 4); outside the original image is transparent."""
    alpha = rgba[..., 3]
    if bbox is None:
        ys, xs = torch.nonzero(alpha > 0.5, as_tuple=True)
        if ys.numel() == 0:
            raise InputError(f"{source}: the alpha channel is empty (no foreground pixel)")
        bbox = (int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1)
    y0, y1, x0, x1 = bbox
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
        tiles = [_opaque_as_rgb(read_image(f)) for f in files]
        sizes = {tuple(t.shape[:2]) for t in tiles}
        if len(sizes) != 1:
            raise InputError(f"{path}: view images have different sizes {sorted(sizes)}")
        if len({t.shape[-1] for t in tiles}) != 1:
            raise InputError(f"{path}: some view images have an alpha channel and some have none")
        raw = torch.stack(tiles)
    else:
        if conv.grid is None:
            raise InputError(f"convention {conv.name!r} has no saved grid layout; give a folder of "
                             f"{conv.num_views} PNGs instead of {path}")
        img = read_image(path)
        rows, cols = conv.grid
        if img.shape[0] % rows or img.shape[1] % cols or img.shape[0] // rows != img.shape[1] // cols:
            # view_res 0: a layout that fixes no tile size (a views file), only the tiles' shape
            want = (f"{cols * conv.view_res} wide x {rows * conv.view_res} high" if conv.view_res > 0
                    else f"width {cols}/{rows} of the height")
            raise InputError(f"{path}: MV grid is {img.shape[1]} wide x {img.shape[0]} high; convention "
                             f"{conv.name!r} expects {rows} rows x {cols} columns of square tiles ({want})")
        raw = split_grid(_opaque_as_rgb(img), rows, cols)
    if raw.shape[1] != raw.shape[2]:
        raise InputError(f"{path}: view images must be square, got {raw.shape[2]} x {raw.shape[1]}")
    if raw.shape[1] < MIN_TILE_PX:
        writes = f" (convention {conv.name!r} writes {conv.view_res} px tiles)" if conv.view_res > 0 else ""
        raise InputError(f"{path}: MV tiles are {raw.shape[2]} x {raw.shape[1]} px; the smallest accepted is "
                         f"{MIN_TILE_PX} x {MIN_TILE_PX}{writes}")
    if raw.shape[-1] == 3:
        _check_border(raw, conv, path)
        tiles = torch.cat([raw, alpha_from_background(raw, conv.background)[..., None]], -1)
    else:
        tiles = raw
    empty = [i for i in range(len(tiles)) if not bool((tiles[i, ..., 3] > 0.5).any())]
    if empty:
        what = "transparent" if raw.shape[-1] == 4 else f"the background {tuple(conv.background)}"
        raise InputError(f"{path}: view(s) {', '.join(map(str, empty))} of {len(tiles)} have no foreground "
                         f"(every pixel is {what})")
    return tiles


def load_normal_maps(path: str | os.PathLike, conv: Convention) -> torch.Tensor:
    """Camera-space MV normal maps (N, res, res, 3) from a normal grid PNG in ``conv``'s layout
    (as the paper's InstantMesh pipeline writes ``<name>_normal.png`` / ``_normal_rmbg.png``) or a
    folder of per-view PNGs ``0.png, 1.png, ...``.

    Encoding: ``rgb = (n + 1) / 2`` with ``n`` in the view's OpenGL camera axes (x right, y up,
    +z toward the camera). A pixel holds a normal where the decoded vector has length 0.75-1.25
    (a flat white or grey background decodes to length 1.73 or 0) and, in an RGBA file, alpha
    > 0.5; elsewhere the result is zero. Normals are unit length."""
    path = Path(path)
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() == ".png"), key=lambda p: (len(p.stem), p.stem))
        if len(files) != conv.num_views:
            raise InputError(f"{path}: holds {len(files)} normal images but convention {conv.name!r} has "
                             f"{conv.num_views} views")
        tiles = [read_image(f) for f in files]
        if len({tuple(t.shape) for t in tiles}) != 1:
            raise InputError(f"{path}: normal images differ in size or channels")
        raw = torch.stack(tiles)
    else:
        if conv.grid is None:
            raise InputError(f"convention {conv.name!r} has no saved grid layout; give a folder of "
                             f"{conv.num_views} normal PNGs instead of {path}")
        img = read_image(path)
        rows, cols = conv.grid
        if img.shape[0] % rows or img.shape[1] % cols or img.shape[0] // rows != img.shape[1] // cols:
            raise InputError(f"{path}: normal grid is {img.shape[1]} wide x {img.shape[0]} high; convention "
                             f"{conv.name!r} expects {rows} rows x {cols} columns of square tiles")
        raw = split_grid(img, rows, cols)
    if raw.shape[1] != raw.shape[2] or raw.shape[1] < MIN_TILE_PX:
        raise InputError(f"{path}: normal tiles must be square and at least {MIN_TILE_PX} px, got "
                         f"{raw.shape[2]} x {raw.shape[1]}")
    n = raw[..., :3] * 2 - 1
    length = n.norm(dim=-1)
    valid = (length > 0.75) & (length < 1.25)
    if raw.shape[-1] == 4:
        valid &= raw[..., 3] > 0.5
    if not bool(valid.any()):
        raise InputError(f"{path}: no pixel decodes to a unit normal (expected rgb = (n + 1) / 2)")
    return F.normalize(n, dim=-1, eps=1e-12) * valid[..., None]


def _opaque_as_rgb(img: torch.Tensor) -> torch.Tensor:
    """An RGBA image whose alpha is opaque everywhere carries no mask: its RGB (the alpha then
    comes from the convention's background, as for RGB files)."""
    if img.shape[-1] == 4 and bool((img[..., 3] >= 1.0).all()):
        return img[..., :3]
    return img


def _check_border(tiles: torch.Tensor, conv: Convention, path: Path) -> None:
    """The outer 2-px ring of RGB tiles (N, h, w, 3) should be the convention's background:
    InputError when most of it is not, a warning when a noticeable part is not."""
    ring = torch.ones(tiles.shape[1:3], dtype=torch.bool)
    ring[2:-2, 2:-2] = False
    border = tiles[:, ring]  # (N, P, 3)
    near = (border - border.new_tensor(conv.background)).abs().amax(-1) <= BACKGROUND_TOL
    frac = float(near.float().mean())
    if frac < BORDER_REFUSE:
        seen = tuple(round(float(c), 2) for c in border[~near].median(0).values)
        raise InputError(f"{path}: the MV tiles' border is {seen}, not convention {conv.name!r}'s background "
                         f"{tuple(conv.background)} ({100 * frac:.0f}% of border pixels match); "
                         f"set backbone.convention to the backbone that wrote it, or give RGBA views")
    if frac < BORDER_WARN:
        log.warning("%s: only %.0f%% of the MV tiles' border is convention %r's background %s; the "
                    "foreground masks may be wrong", path, 100 * frac, conv.name, tuple(conv.background))
