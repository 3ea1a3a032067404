"""Time the simulated backbone at default settings and draw ``docs/img/simulated_backbone.png``.

    python docs/scripts/simulated_backbone.py [OBJECT_DIR] [--out docs/img/simulated_backbone.png]

Rows: input image + GT MV views | warped MV views (first cell: |warped - GT| of view 0, x4) |
initial mesh renders (first cell: the initial mesh at the input camera). Prints JSON timings.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from PIL import Image, ImageDraw

from fancy123 import paths
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.render import render_rgba

TILE = 160


def _tile(img: torch.Tensor) -> Image.Image:
    rgb = (img[..., :3].clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
    return Image.fromarray(rgb).resize((TILE, TILE), Image.BILINEAR)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("object", nargs="?", default=str(paths.EXAMPLE_OBJECT))
    ap.add_argument("--out", default=str(paths.REPO_ROOT / "docs" / "img" / "simulated_backbone.png"))
    args = ap.parse_args()

    simulated_backbone(OmegaConf.create({"object": args.object, "remesh_faces": 2000, "view_res": 32,
                                         "input_res": 32}), StageContext())  # warm numba kernels
    t = time.perf_counter()
    out = simulated_backbone(OmegaConf.create({"object": args.object}), StageContext())
    total = time.perf_counter() - t
    timings = {k: round(v, 3) for k, v in out.eval_info["timings"].items()}
    timings["wall"] = round(total, 3)
    print(json.dumps({"object": Path(args.object).name, "faces": out.state.mesh.num_faces,
                      "grid": out.eval_info["remesh_grid"], "timings_s": timings}))

    conv = get_convention(out.state.convention)
    views = out.state.views
    with torch.no_grad():
        gt_mv = render_rgba(out.ground_truth, views.cameras, background=conv.background)
        init_mv = render_rgba(out.state.mesh, views.cameras, background=conv.background)
        init_in = render_rgba(out.state.mesh, out.eval_info["input_camera"], background=conv.background)[0]
    diff = ((views.images[0, ..., :3] - gt_mv[0, ..., :3]).abs() * 4).clamp(0, 1)
    rows = [
        ("input | GT MV views", [out.state.input_image] + list(gt_mv)),
        ("|warped-GT|x4 | warped MV views", [diff] + list(views.images)),
        ("initial mesh: input view | MV views", [init_in] + list(init_mv)),
    ]
    label_h = 18
    canvas = Image.new("RGB", (TILE * 7, (TILE + label_h) * len(rows)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for r, (label, tiles) in enumerate(rows):
        y = r * (TILE + label_h)
        draw.text((4, y + 3), label, fill=(0, 0, 0))
        for c, img in enumerate(tiles):
            canvas.paste(_tile(img), (c * TILE, y + label_h))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    canvas.save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
