"""``turntable.gif``: the backbone's mesh and the final mesh turning side by side.

The camera circles the vertical axis at the input's elevation (the found input camera when a
stage found one, else the convention's input view), starting at the input view, with the
convention's input optics; both meshes turn together, so a frame compares them from one
direction. A run with one stage shows that stage alone.
"""
from __future__ import annotations

import numpy as np
import torch
from PIL import Image, ImageDraw

from .cameras import Cameras, camera_azimuth, camera_elevation
from .conventions import get_convention
from .state import StageRecord, State

LABEL_H = 22


def turntable_cameras(state: State, frames: int, res: int) -> Cameras:
    """``frames`` cameras (``res`` px) evenly around the vertical axis at the input's elevation,
    the first at the input view."""
    conv = get_convention(state.convention)
    cam = state.input_camera
    el, az = (camera_elevation(cam), camera_azimuth(cam)) if cam is not None else (0.0, 0.0)
    azimuths = az + 360.0 * np.arange(frames) / frames
    optics = dict(fov_y_deg=conv.input_fov_y_deg) if conv.input_fov_y_deg else dict(ortho_extent=conv.ortho_extent)
    return Cameras.from_orbit(np.full(frames, el), azimuths, conv.input_distance, res, device=state.device, **optics)


def make_turntable(state: State, records: list[StageRecord], frames: int = 24, res: int = 256,
                   renderer=None) -> list[Image.Image]:
    """``frames`` RGB images, each the first and the last stage's meshes side by side (``res``
    px tiles under a label row) from one camera of :func:`turntable_cameras`."""
    from .render import render_rgba

    if not records:
        raise ValueError("make_turntable needs at least one stage")
    shown = [records[0]] if len(records) == 1 else [records[0], records[-1]]
    labels = [f"{r.name} ({r.mesh.num_faces // 1000}k faces)" for r in shown]
    if len(shown) == 2:
        labels[1] = "final: " + labels[1]
    cams = turntable_cameras(state, frames, res)
    tiles = []  # per mesh: (frames, res, res, 3) uint8
    with torch.no_grad():
        for rec in shown:
            mesh = rec.mesh.to(state.device)
            rgb = torch.cat([render_rgba(mesh, cams[i:i + 8], background=(1, 1, 1), renderer=renderer)[..., :3]
                             for i in range(0, frames, 8)])
            tiles.append((rgb.clamp(0, 1) * 255 + 0.5).to(torch.uint8).cpu().numpy())
    images = []
    for f in range(frames):
        canvas = Image.new("RGB", (res * len(shown), LABEL_H + res), "white")
        draw = ImageDraw.Draw(canvas)
        for c, label in enumerate(labels):
            draw.text((c * res + 4, 4), label, fill=(0, 0, 0))
            canvas.paste(Image.fromarray(tiles[c][f]), (c * res, LABEL_H))
        images.append(canvas)
    return images


def save_gif(images: list[Image.Image], path, seconds: float = 4.0) -> None:
    """Write ``images`` as a looping GIF lasting ``seconds`` per turn (to ``path``: a file or a
    binary stream)."""
    duration = max(20, int(round(1000 * seconds / len(images))))
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)
