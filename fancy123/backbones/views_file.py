"""The views file: MV images a backbone plugin's run mode saves for a tool that writes none.

TripoSR, SF3D, TRELLIS and Hunyuan3D-2 save a mesh but no multiview (MV) images. Their plugins'
run modes render (or capture) views from the tool's own representation and save them beside
the tool's files, so the import mode can hand them to the enhancers that need views:

- ``<sample>/fancy123_views.png``: the views side by side (1 row x N square tiles), RGB on
  the flat ``background`` (alpha then comes from it) or RGBA (alpha as saved);
- ``<sample>/fancy123_views.json``: the cameras, in the project frame (Y up, the input view
  looks from +Z; :mod:`fancy123.cameras`)::

      {"format": "fancy123-views", "version": 1, "source": "triposr run mode",
       "elevations": [0, 0, 0, 0], "azimuths": [0, 90, 180, 270],   # degrees, one per tile
       "distance": 1.9, "fov_y_deg": 40.0, "ortho_extent": null,     # one of the two is null
       "center": [0, 0, 0],                                           # the point the cameras look at
       "background": [1, 1, 1]}

Distances and ``center`` are in the units of the imported mesh (the tool's own scale).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import torch

from ..cameras import Cameras
from ..conventions import Convention
from ..state import InputError, Views
from ..io.atomic import atomic_write

VIEWS_PNG = "fancy123_views.png"
VIEWS_JSON = "fancy123_views.json"
FORMAT = "fancy123-views"
VERSION = 1


def views_paths(folder: str | os.PathLike) -> tuple[Path, Path]:
    """(png, json) of the views file in ``folder``."""
    folder = Path(folder)
    return folder / VIEWS_PNG, folder / VIEWS_JSON


def has_views(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` holds both parts of the views file; InputError naming the missing part
    when it holds only one (half a views file is a copy gone wrong, not "no views")."""
    png, js = views_paths(folder)
    if png.is_file() != js.is_file():
        have, missing = (png, js) if png.is_file() else (js, png)
        raise InputError(f"{missing}: not found beside {have.name} (the views file is the pair {VIEWS_PNG} + "
                         f"{VIEWS_JSON}); restore it, or set backbone.views=false to import without views")
    return png.is_file()


def write_views(folder: str | os.PathLike, tiles: torch.Tensor, elevations, azimuths, distance: float, *,
                fov_y_deg: float | None = None, ortho_extent: float | None = None, center=(0.0, 0.0, 0.0),
                background=(1.0, 1.0, 1.0), source: str = "") -> tuple[Path, Path]:
    """Save ``tiles`` (N, h, w, 3 or 4) float [0, 1] with their cameras (project frame, degrees)
    as the views file in ``folder``, atomically; returns (png, json)."""
    from ..io.images import merge_grid, save_image
    if tiles.ndim != 4 or tiles.shape[1] != tiles.shape[2] or tiles.shape[-1] not in (3, 4):
        raise ValueError(f"tiles must be (N, h, h, 3|4), got {tuple(tiles.shape)}")
    n = tiles.shape[0]
    if len(elevations) != n or len(azimuths) != n:
        raise ValueError(f"{n} tiles but {len(elevations)} elevations and {len(azimuths)} azimuths")
    if (fov_y_deg is None) == (ortho_extent is None):
        raise ValueError("give exactly one of fov_y_deg and ortho_extent")
    png, js = views_paths(folder)
    save_image(merge_grid(tiles.detach().float().cpu(), 1, n), png)
    meta = {"format": FORMAT, "version": VERSION, "source": source,
            "elevations": [float(e) for e in elevations], "azimuths": [float(a) for a in azimuths],
            "distance": float(distance), "fov_y_deg": None if fov_y_deg is None else float(fov_y_deg),
            "ortho_extent": None if ortho_extent is None else float(ortho_extent),
            "center": [float(c) for c in center], "background": [float(b) for b in background]}
    with atomic_write(js) as tmp:
        tmp.write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    return png, js


def _number(meta: dict, key: str, path: Path, positive: bool = True) -> float:
    value = meta.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (positive and value <= 0):
        raise InputError(f"{path}: {key!r} must be a {'positive ' if positive else ''}number, got {value!r}")
    return float(value)


def _numbers(meta: dict, key: str, path: Path, n: int | None = None) -> list[float]:
    value = meta.get(key)
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              and math.isfinite(v) for v in value):
        raise InputError(f"{path}: {key!r} must be a list of numbers, got {value!r}")
    if n is not None and len(value) != n:
        raise InputError(f"{path}: {key!r} must have {n} entries, got {len(value)}")
    return [float(v) for v in value]


def read_views(folder: str | os.PathLike, tool: str, device=None) -> Views:
    """The views file in ``folder`` as :class:`~fancy123.state.Views` (cameras in the project
    frame). InputError, one line naming the file, when a part is missing or malformed."""
    from ..io.images import load_mv_views
    png, js = views_paths(folder)
    for path in (png, js):
        if not path.is_file():
            raise InputError(f"{path}: not found; {tool} saves no multiview images, so the views come from "
                             f"the fancy123 views file ({VIEWS_PNG} + {VIEWS_JSON}) that `backbone.run=true` "
                             f"writes (set backbone.views=false to import without views)")
    try:
        meta = json.loads(js.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{js}: not a readable JSON file ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputError(f"{js}: not a fancy123 views file (\"format\": {FORMAT!r} missing)")
    if meta.get("version") != VERSION:
        raise InputError(f"{js}: views file version {meta.get('version')!r}; this fancy123 reads version {VERSION}")
    elevations = _numbers(meta, "elevations", js)
    n = len(elevations)
    if n == 0:
        raise InputError(f"{js}: 'elevations' is empty (no views)")
    azimuths = _numbers(meta, "azimuths", js, n)
    center = _numbers(meta, "center", js, 3) if "center" in meta else [0.0, 0.0, 0.0]
    background = _numbers(meta, "background", js, 3) if "background" in meta else [1.0, 1.0, 1.0]
    if not all(0.0 <= b <= 1.0 for b in background):
        raise InputError(f"{js}: 'background' must be an RGB colour in [0, 1], got {background}")
    distance = _number(meta, "distance", js)
    fov = None if meta.get("fov_y_deg") is None else _number(meta, "fov_y_deg", js)
    extent = None if meta.get("ortho_extent") is None else _number(meta, "ortho_extent", js)
    if (fov is None) == (extent is None):
        raise InputError(f"{js}: give exactly one of 'fov_y_deg' (perspective) and 'ortho_extent' (orthographic)")
    if fov is not None and not fov < 180:
        raise InputError(f"{js}: 'fov_y_deg' must be below 180, got {fov}")
    layout = Convention(name=f"{tool} views file", elevations=tuple(elevations), azimuths=tuple(azimuths),
                        distance=distance, fov_y_deg=fov, ortho_extent=extent, view_res=0,
                        background=tuple(background), grid=(1, n), input_distance=distance, input_fov_y_deg=fov,
                        elevation_absolute=True, azimuth_absolute=True)
    images = load_mv_views(png, layout)
    cams = Cameras.from_orbit(elevations, azimuths, distance, images.shape[1], fov_y_deg=fov, ortho_extent=extent)
    if any(center):
        # cameras looking at ``center``: x_cam = R (x - c) + t
        w2c = cams.world_to_cam.clone()
        c = torch.tensor(center, dtype=w2c.dtype)
        w2c[:, :3, 3] -= w2c[:, :3, :3] @ c
        cams = Cameras(w2c, cams.projection, cams.resolution, cams.kind)
    views = Views(images, cams)
    return views if device is None else views.to(device)
