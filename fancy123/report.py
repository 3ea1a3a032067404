"""``report.png``: the input and every stage's mesh rendered side by side.

Rows: the input view (at the found input camera when a stage found it), a side view, a zoomed
centre crop, an overlay of the input on the input-view render (half each) and their difference
``1 - min(1, 3 |input - render|)`` per channel (white where they agree). Reading the overlay and
difference rows of the stages before and after ``fidelity`` shows what the deformation fixed.
The header names the input camera and the search's confidence when a camera search ran.
When a ``geometry`` stage ran, one more row shows every stage's normals at the first MV view
beside that view's target normal map (input column), both as ``(n + 1) / 2`` in camera axes.
"""
from __future__ import annotations

import json

import numpy as np
import torch
from PIL import Image, ImageDraw, PngImagePlugin

from .cameras import Cameras
from .conventions import get_convention
from .state import Mesh, StageRecord, State

LABEL_H = 22
LAYOUT_KEY = "fancy123-report"  # PNG text chunk: the tiles' layout, for the sweep comparison (fancy123.sweep)
ROWS = ("input view", "side view (el 20, az 150)", "zoom (centre, 2x)", "overlay with input", "difference x3")


def input_view(state: State, res: int) -> Cameras:
    """The input camera rendering at ``res``: the found one, else the convention's input view at
    elevation 0 and azimuth 0."""
    if state.input_camera is not None:
        return state.input_camera.with_resolution(res)
    return get_convention(state.convention).input_cameras(0.0, 0.0, res=res, device=state.device)


def report_cameras(state: State, res: int) -> tuple[Cameras, Cameras]:
    """(input view at 2x ``res`` for the full view and the zoomed crop, one side view at ``res``)."""
    conv = get_convention(state.convention)
    cam = input_view(state, 2 * res)
    side = Cameras.from_orbit([20.0], [150.0], conv.input_distance, res, fov_y_deg=conv.input_fov_y_deg,
                              ortho_extent=None if conv.input_fov_y_deg else conv.ortho_extent, device=state.device)
    return cam, side


def face_count(n: int) -> str:
    """A face count for a label: ``600``, ``1.5k``, ``54k``."""
    return str(n) if n < 1000 else f"{n / 1000:.1f}k" if n < 10_000 else f"{n // 1000}k"


def _area(img: torch.Tensor, res: int) -> torch.Tensor:
    return torch.nn.functional.interpolate(img.permute(2, 0, 1)[None], size=(res, res), mode="area")[0].permute(1, 2, 0)


def _render_tiles(mesh: Mesh, cams: tuple[Cameras, Cameras], res: int, renderer,
                  input_full: torch.Tensor) -> list[np.ndarray]:
    from .render import render_rgba

    with torch.no_grad():
        front = render_rgba(mesh, cams[0], background=(1, 1, 1), renderer=renderer)[0, ..., :3]
        side = render_rgba(mesh, cams[1], background=(1, 1, 1), renderer=renderer)[0, ..., :3]
    full = _area(front, res)
    q = res // 2  # zoom: the centre of the 2x render, twice the detail of the full tile
    crop = front[q: q + res, q: q + res]
    inp = input_full.to(full)
    overlay = 0.5 * full + 0.5 * inp
    diff = 1 - (3 * (full - inp).abs()).clamp(0, 1)
    return [t.clamp(0, 1).cpu().numpy() for t in (full, side, crop, overlay, diff)]


def camera_line(state: State, records: list[StageRecord]) -> str:
    """One line naming the input camera found by a camera search (empty when none ran)."""
    est = state.artifacts.get("camera_estimate")
    if est is None:
        return ""
    fov = "orthographic" if est.fov_y_deg is None else f"fov {est.fov_y_deg:.1f}"
    return (f"input camera: elevation {est.elevation:.1f}, azimuth {est.azimuth:.1f}, scale {est.scale:.2f}, "
            f"{fov}; "
            f"confidence {est.confidence:.2f}, silhouette IoU {est.iou:.3f}" + ("; " + est.notes[0] if est.notes else ""))


NORMAL_ROW = "normals, MV view 0 (input column: target)"


def _normal_tile(normals: torch.Tensor, cameras: Cameras, res: int) -> np.ndarray:
    """World normals (1, H, W, 3) of view 0 shown as (n_cam + 1) / 2 on white, ``res`` px."""
    n = normals[0] @ cameras.world_to_cam[0, :3, :3].T.to(normals)
    covered = normals[0].norm(dim=-1, keepdim=True) > 0.5
    img = torch.where(covered, (n + 1) / 2, torch.ones_like(n))
    return _area(img.float(), res).clamp(0, 1).cpu().numpy()


def _normal_row(state: State, records: list[StageRecord], res: int, renderer) -> list[np.ndarray] | None:
    """The normal-map row (input column first), or None when no geometry stage ran."""
    views = state.views
    if "geometry" not in [r.name for r in records] or views is None or views.normals is None:
        return None
    from .render import render_normals

    cam = views.cameras[0:1].to(state.device)
    row = [_normal_tile(views.normals[:1].to(state.device), cam, res)]
    with torch.no_grad():
        for rec in records:
            row.append(_normal_tile(render_normals(rec.mesh.to(state.device), cam, renderer=renderer), cam, res))
    return row


def make_report(state: State, records: list[StageRecord], res: int = 256, renderer=None) -> Image.Image:
    """Columns: input image, then each stage; rows: :data:`ROWS` (and :data:`NORMAL_ROW` after a
    geometry stage)."""
    cams = report_cameras(state, res)
    inp = state.input_image.detach().cpu().float()
    rgb = inp[..., :3] * inp[..., 3:] + (1 - inp[..., 3:])
    inp_t = torch.nn.functional.interpolate(rgb.permute(2, 0, 1)[None], size=(2 * res, 2 * res), mode="bilinear",
                                            antialias=True, align_corners=False)[0].permute(1, 2, 0)
    inp_full = _area(inp_t, res)
    inp_crop = inp_t[res // 2: res // 2 + res, res // 2: res // 2 + res]
    blank = np.ones((res, res, 3), np.float32)
    columns = [("input image", [inp_full.numpy(), blank, inp_crop.numpy(), inp_full.numpy(), blank])]
    for rec in records:
        columns.append((f"{rec.name} ({face_count(rec.mesh.num_faces)} f, {rec.seconds:.1f}s)",
                        _render_tiles(rec.mesh.to(state.device), cams, res, renderer, inp_full)))
    rows = list(ROWS)
    normal_row = _normal_row(state, records, res, renderer)
    if normal_row is not None:
        rows.append(NORMAL_ROW)
        for (_, tiles), tile in zip(columns, normal_row):
            tiles.append(tile)
    header = camera_line(state, records)
    top = LABEL_H * (2 if header else 1)
    width, height = res * len(columns), top + len(rows) * res
    canvas = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(canvas)
    if header:
        draw.text((4, 4), header, fill=(0, 0, 0))
    for c, (label, tiles) in enumerate(columns):
        draw.text((c * res + 4, top - LABEL_H + 4), label, fill=(0, 0, 0))
        for r, tile in enumerate(tiles):
            canvas.paste(Image.fromarray((tile * 255 + 0.5).astype(np.uint8)), (c * res, top + r * res))
    for r, name in enumerate(rows):
        draw.text((4, top + r * res + 4), name, fill=(90, 90, 90))
    est = state.artifacts.get("camera_estimate")
    camera = "" if est is None else f"camera el {est.elevation:.0f} az {est.azimuth:.0f}, conf {est.confidence:.2f}"
    canvas.info[LAYOUT_KEY] = json.dumps({"res": res, "top": top, "columns": [c[0] for c in columns],
                                          "rows": rows, "camera": camera})
    return canvas


def save_report(image: Image.Image, path) -> None:
    """Write a :func:`make_report` image as PNG with its layout in a text chunk (``path``: a file
    or a binary stream)."""
    info = PngImagePlugin.PngInfo()
    if LAYOUT_KEY in image.info:
        info.add_text(LAYOUT_KEY, image.info[LAYOUT_KEY])
    image.save(path, format="PNG", pnginfo=info)


def report_layout(image: Image.Image) -> dict | None:
    """The layout a saved report carries (``res``, ``top``, ``columns``, ``rows``), or None for a
    PNG without one (another program's, or a report written before layouts were stored)."""
    text = image.info.get(LAYOUT_KEY)  # a PNG's text chunks load into info
    if not text:
        return None
    try:
        layout = json.loads(text)
        return layout if {"res", "top", "columns", "rows"} <= set(layout) else None
    except (ValueError, TypeError):
        return None
