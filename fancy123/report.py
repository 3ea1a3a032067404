"""``report.png``: the input and every stage's mesh rendered side by side."""
from __future__ import annotations

import numpy as np
import torch
from PIL import Image, ImageDraw

from .cameras import Cameras
from .conventions import get_convention
from .state import Mesh, StageRecord, State

LABEL_H = 22


def report_cameras(state: State, res: int) -> tuple[Cameras, Cameras]:
    """(input view at 2x ``res`` for the full view and the zoomed crop, one side view at ``res``)."""
    conv = get_convention(state.convention)
    cam = state.input_camera.with_resolution(2 * res) if state.input_camera is not None else \
        conv.input_cameras(0.0, 0.0, res=2 * res, device=state.device)
    side = Cameras.from_orbit([20.0], [150.0], conv.input_distance, res, fov_y_deg=conv.input_fov_y_deg,
                              ortho_extent=None if conv.input_fov_y_deg else conv.ortho_extent, device=state.device)
    return cam, side


def _render_tiles(mesh: Mesh, cams: tuple[Cameras, Cameras], res: int, renderer) -> list[np.ndarray]:
    from .render import render_rgba

    with torch.no_grad():
        front = render_rgba(mesh, cams[0], background=(1, 1, 1), renderer=renderer)[0, ..., :3]
        side = render_rgba(mesh, cams[1], background=(1, 1, 1), renderer=renderer)[0, ..., :3]
    full = torch.nn.functional.interpolate(front.permute(2, 0, 1)[None], size=(res, res), mode="area")[0].permute(1, 2, 0)
    q = res // 2  # zoom: the centre of the 2x render, twice the detail of the full tile
    crop = front[q: q + res, q: q + res]
    return [t.clamp(0, 1).cpu().numpy() for t in (full, side, crop)]


def make_report(state: State, records: list[StageRecord], res: int = 256, renderer=None) -> Image.Image:
    """Columns: input image, then each stage; rows: input view, side view, zoomed centre crop."""
    cams = report_cameras(state, res)
    inp = state.input_image.detach().cpu()
    rgb = inp[..., :3] * inp[..., 3:] + (1 - inp[..., 3:])
    inp_t = torch.nn.functional.interpolate(rgb.permute(2, 0, 1)[None], size=(2 * res, 2 * res), mode="bilinear",
                                            antialias=True, align_corners=False)[0].permute(1, 2, 0)
    inp_full = torch.nn.functional.interpolate(inp_t.permute(2, 0, 1)[None], size=(res, res), mode="area")[0].permute(1, 2, 0)
    inp_crop = inp_t[res // 2: res // 2 + res, res // 2: res // 2 + res]
    columns = [("input image", [inp_full.numpy(), np.ones((res, res, 3), np.float32), inp_crop.numpy()])]
    for rec in records:
        columns.append((f"{rec.name} ({rec.mesh.num_faces // 1000}k f, {rec.seconds:.1f}s)",
                        _render_tiles(rec.mesh.to(state.device), cams, res, renderer)))
    width, height = res * len(columns), LABEL_H + 3 * res
    canvas = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(canvas)
    for c, (label, tiles) in enumerate(columns):
        draw.text((c * res + 4, 4), label, fill=(0, 0, 0))
        for r, tile in enumerate(tiles):
            canvas.paste(Image.fromarray((tile * 255 + 0.5).astype(np.uint8)), (c * res, LABEL_H + r * res))
    for r, name in enumerate(("input view", "side view (el 20, az 150)", "zoom (centre, 2x)")):
        draw.text((4, LABEL_H + r * res + 4), name, fill=(90, 90, 90))
    return canvas
