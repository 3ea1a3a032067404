"""Picture of the epipolar tangency error (docs/fidelity.md, "Camera search"): for one object and
input elevation of the simulated backbone, the input and each MV view, with the MV view's own
outline tangents from the input camera's epipole (blue) and the input's tangents transferred into
the view at the true camera (green) and at a wrong one (red, ``--off`` degrees of elevation away).
At the true camera the green lines touch the view's silhouette; at the wrong one they cut it or miss.

    python docs/scripts/tangency_picture.py OBJ ELEV docs/img/OUT.png [--off -5]
"""
import argparse
import os
import re
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.enhancers.camera_search.search import make_cameras
from fancy123.enhancers.camera_search.tangency import TangencyScorer
from fancy123.eval.protocol import camera_elevation
from fancy123.render import default_renderer

TILE = 256


def to_px(x, y, size):
    return (x + 1) / 2 * size, (1 - y) / 2 * size


def draw_line(draw: ImageDraw.ImageDraw, line, size, colour, width=2):
    """A line a x + b y + c = 0 in NDC across the tile."""
    a, b, c = (float(v) for v in line)
    if abs(b) > abs(a):
        xs = np.array([-1.0, 1.0])
        ys = -(a * xs + c) / b
    else:
        ys = np.array([-1.0, 1.0])
        xs = -(b * ys + c) / a
    p = [to_px(x, y, size) for x, y in zip(xs, ys)]
    draw.line(p, fill=colour, width=width)


def composite(img: torch.Tensor) -> Image.Image:
    rgb = img[..., :3] * img[..., 3:] + (1 - img[..., 3:])
    arr = (rgb.clamp(0, 1).cpu().numpy() * 255).astype(np.uint8)
    return Image.fromarray(arr).resize((TILE, TILE), Image.BILINEAR)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("object")
    ap.add_argument("elevation", type=float)
    ap.add_argument("out")
    ap.add_argument("--off", type=float, default=-5.0, help="elevation error of the wrong camera (degrees)")
    args = ap.parse_args([" " + a if re.match(r"-\d", a) else a for a in sys.argv[1:]])
    torch.set_num_threads(1)
    root = Path(os.environ.get("FANCY123_GSO_ROOT", "shared/gso"))
    ctx = StageContext(renderer=default_renderer())
    res = simulated_backbone({"object": str(root / args.object), "input_elevation": args.elevation}, ctx)
    st = res.state
    conv = get_convention(st.convention)
    true_el = camera_elevation(res.eval_info["input_camera"])
    scorer = TangencyScorer(st.input_image[..., 3], st.views.images[..., 3], st.views.cameras)
    cams = make_cameras(conv, [true_el, true_el + args.off], [0.0, 0.0], 1.0, None, TILE)
    cost = scorer.cost(cams)
    tiles = [composite(st.input_image)]
    ImageDraw.Draw(tiles[0]).text((4, 4), f"input, el {true_el:.0f}", fill=(0, 0, 0))
    for k, Fm, t_in, t_v, _ in scorer.pairs(cams):
        tile = composite(st.views.images[k])
        draw = ImageDraw.Draw(tile)
        e_v = torch.linalg.svd(Fm[0]).U[:, -1]  # the view's epipole (true camera): e_v^T F = 0
        for p in t_v[0]:  # the view's own tangents, through that epipole
            draw_line(draw, torch.linalg.cross(e_v, torch.cat([p, p.new_ones(1)]), dim=0), TILE, (40, 90, 230), 1)
        for j, colour in ((1, (220, 30, 30)), (0, (20, 170, 60))):  # the input's tangents, transferred
            for p in t_in[j]:
                draw_line(draw, Fm[j] @ torch.cat([p, p.new_ones(1)]), TILE, colour)
        draw.text((4, 4), f"view {k}", fill=(0, 0, 0))
        tiles.append(tile)
    grid = Image.new("RGB", (TILE * len(tiles), TILE + 20), (255, 255, 255))
    for i, t in enumerate(tiles):
        grid.paste(t, (i * TILE, 20))
    ImageDraw.Draw(grid).text(
        (4, 4), f"{args.object}: green = input tangents at the true camera (el {true_el:.0f}, error "
                f"{cost[0] ** 0.5 * st.input_image.shape[0] / 2:.1f} px RMS), red = at el {true_el + args.off:.0f} "
                f"({cost[1] ** 0.5 * st.input_image.shape[0] / 2:.1f} px), blue = the view's own tangents",
        fill=(0, 0, 0))
    grid.save(args.out)
    print("wrote", args.out, "cost", cost)


if __name__ == "__main__":
    main()
