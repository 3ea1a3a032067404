"""``turntable.gif``: the backbone's mesh and the final mesh turning side by side.

The camera is the input camera turned about the vertical axis through the origin: frame 0 is the
input view (the found input camera, with its scale and field of view, when a stage found one;
else the convention's input view at elevation 0, as in ``report.png``). Both meshes turn
together, so a frame compares them from one direction. A run with one stage shows that stage
alone.
"""
from __future__ import annotations

import math
import textwrap
from dataclasses import replace

import numpy as np
import torch
from PIL import Image, ImageDraw

from .cameras import Cameras
from .report import face_count, input_view
from .state import StageRecord, State

LABEL_LINE = 12  # pixels per label line


def turntable_cameras(state: State, frames: int, res: int) -> Cameras:
    """``frames`` cameras (``res`` px): the input camera (see the module docstring) turned by
    ``360 k / frames`` degrees about the world's vertical axis, k = 0 .. frames - 1."""
    cam = input_view(state, res)[0:1]
    t = torch.tensor([2 * math.pi * k / frames for k in range(frames)], dtype=cam.world_to_cam.dtype,
                     device=cam.device)
    turn = torch.zeros(frames, 4, 4, dtype=t.dtype, device=t.device)  # world turned by -t: the camera by +t
    turn[:, 0, 0], turn[:, 0, 2], turn[:, 2, 0], turn[:, 2, 2] = t.cos(), -t.sin(), t.sin(), t.cos()
    turn[:, 1, 1] = turn[:, 3, 3] = 1
    return replace(cam, world_to_cam=cam.world_to_cam @ turn, projection=cam.projection.expand(frames, 4, 4).clone())


def make_turntable(state: State, records: list[StageRecord], frames: int = 24, res: int = 256,
                   renderer=None) -> list[Image.Image]:
    """``frames`` RGB images, each the first and the last stage's meshes side by side (``res``
    px tiles under their labels) from one camera of :func:`turntable_cameras`."""
    from .eval.protocol import render_views

    if not records:
        raise ValueError("make_turntable needs at least one stage")
    shown = [records[0]] if len(records) == 1 else [records[0], records[-1]]
    labels = [f"{r.name} ({face_count(r.mesh.num_faces)} faces)" for r in shown]
    if len(shown) == 2:
        labels[1] = "final: " + labels[1]
    lines = [textwrap.wrap(label, max(8, res // 6)) for label in labels]  # about 6 px per character
    top = LABEL_LINE * max(len(x) for x in lines) + 6
    cams = turntable_cameras(state, frames, res)
    tiles = []  # per mesh: (frames, res, res, 3) uint8
    for rec in shown:
        rgb = render_views(rec.mesh.to(state.device), cams, renderer)[..., :3]
        tiles.append((rgb.clamp(0, 1) * 255 + 0.5).to(torch.uint8).cpu().numpy())
    images = []
    for f in range(frames):
        canvas = Image.new("RGB", (res * len(shown), top + res), "white")
        draw = ImageDraw.Draw(canvas)
        for c, label in enumerate(lines):
            for i, line in enumerate(label):
                draw.text((c * res + 4, 3 + i * LABEL_LINE), line, fill=(0, 0, 0))
            canvas.paste(Image.fromarray(tiles[c][f]), (c * res, top))
        images.append(canvas)
    return images


def save_gif(images: list[Image.Image], path, seconds: float = 4.0) -> None:
    """Write ``images`` as a looping GIF lasting ``seconds`` per turn, or 20 ms per frame where
    that is longer (GIF viewers' shortest frame time; above 200 frames) (to ``path``: a file or
    a binary stream)."""
    duration = max(20, int(round(1000 * seconds / len(images))))
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0)
