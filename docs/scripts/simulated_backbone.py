"""Draw the simulated backbone's defects, each alone, and time the backbone at its defaults.

    python docs/scripts/simulated_backbone.py [OBJECT_DIR] [--out-dir docs/img]

Writes ``simulated_backbone.png`` (input, GT MV views, the default MV views, the default
initial mesh) and one ``simulated_<defect>.png`` per defect: the backbone with every defect
off against the same with only that defect at its default, at two views, with their
difference. Prints JSON timings of a default run.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from fancy123 import paths
from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.cameras import Cameras
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.render import render_normals, render_rgba

TILE = 200
LABEL_H = 18
VIEWS = (0, 3)  # MV tiles drawn (InstantMesh: azimuth 30 / elevation 20, azimuth 210 / elevation -10)
NONE = dict(mv_warp_px=0.0, mv_warp_fine_px=0.0, mv_color_jitter=0.0, mv_detail_noise=0.0,
            normal_residual_px=0.0, normal_noise_deg=0.0, geometry_smooth=0.0, flatten=0.0, distort=0.0,
            blur=0.0)


def _tile(img: torch.Tensor) -> Image.Image:
    arr = img[..., :3].clamp(0, 1).cpu().numpy() if img.ndim == 3 else img[..., None].expand(*img.shape, 3).clamp(0, 1).cpu().numpy()
    return Image.fromarray((arr * 255 + 0.5).astype(np.uint8)).resize((TILE, TILE), Image.NEAREST)


def _figure(rows: list[tuple[str, list[torch.Tensor]]], path: Path) -> None:
    cols = max(len(t) for _, t in rows)
    canvas = Image.new("RGB", (TILE * cols, (TILE + LABEL_H) * len(rows)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for r, (label, tiles) in enumerate(rows):
        y = r * (TILE + LABEL_H)
        draw.text((4, y + 3), label, fill=(0, 0, 0))
        for c, img in enumerate(tiles):
            canvas.paste(_tile(img), (c * TILE, y + LABEL_H))
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)
    print(f"wrote {path}")


def _normal_rgb(n: torch.Tensor) -> torch.Tensor:
    """World normals (H, W, 3) as colours; background white."""
    fg = n.norm(dim=-1, keepdim=True) > 0.5
    return torch.where(fg, n * 0.5 + 0.5, torch.ones_like(n))


def _angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle (H, W) in degrees between normal maps, 0 where either is background."""
    fg = (a.norm(dim=-1) > 0.5) & (b.norm(dim=-1) > 0.5)
    return torch.rad2deg(torch.acos((a * b).sum(-1).clamp(-1, 1))) * fg


def _side_cameras(res: int) -> Cameras:
    conv = get_convention("instantmesh")
    return Cameras.from_orbit([0.0, 0.0], [0.0, 90.0], conv.distance, res, fov_y_deg=conv.fov_y_deg)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("object", nargs="?", default=str(paths.EXAMPLE_OBJECT))
    ap.add_argument("--out-dir", default=str(paths.REPO_ROOT / "docs" / "img"))
    args = ap.parse_args()
    out_dir = Path(args.out_dir)
    ctx = StageContext()
    base = SimulatedBackboneConfig(object=args.object)
    defaults = dataclasses.asdict(base)

    simulated_backbone(dataclasses.replace(base, remesh_faces=2000, view_res=32, input_res=32), ctx)  # warm-up
    t = time.perf_counter()
    full = simulated_backbone(base, ctx)
    wall = time.perf_counter() - t
    timings = {k: round(v, 3) for k, v in full.eval_info["timings"].items()}
    print(json.dumps({"object": Path(args.object).name, "faces": full.state.mesh.num_faces, "wall_s": round(wall, 3),
                      "timings_s": timings}))

    conv = get_convention(full.state.convention)
    views = full.state.views
    with torch.no_grad():
        init_mv = render_rgba(full.state.mesh, views.cameras, background=conv.background)
        init_in = render_rgba(full.state.mesh, full.eval_info["input_camera"], background=conv.background)[0]
    _figure([("input | ground-truth MV views", [full.state.input_image] + list(full.eval_info["mv_clean_images"])),
             ("MV views as the backbone hands them over (all defects at their defaults)", [torch.ones_like(init_in)] + list(views.images)),
             ("initial mesh: input view | MV views", [init_in] + list(init_mv))], out_dir / "simulated_backbone.png")

    clean = simulated_backbone(dataclasses.replace(base, **NONE), ctx)
    c_state, c_info = clean.state, clean.eval_info
    side = _side_cameras(320)
    with torch.no_grad():
        c_normals_render = render_normals(c_state.mesh, side)
        c_colour_render = render_rgba(c_state.mesh, side)

    for key in NONE:
        alone = simulated_backbone(dataclasses.replace(base, **{**NONE, key: defaults[key]}), ctx)
        s, info = alone.state, alone.eval_info
        label = f"{key}={defaults[key]:g}"
        rows = []
        if key.startswith("mv_"):
            for k in VIEWS:
                gain = 10 if key == "mv_detail_noise" else 4
                diff = ((s.views.rgb[k] - c_state.views.rgb[k]).abs() * gain).clamp(0, 1)
                row = [c_state.views.images[k], s.views.images[k], 1 - diff]
                if "warp" in key:
                    field = info["mv_warp_fields"][k].norm(dim=-1)
                    row.append(1 - field / field.max().clamp_min(1e-6))
                rows.append((f"view {k}: all off | {label} alone | |diff| x{gain} (dark = large)"
                             + (" | |warp| (dark = max)" if "warp" in key else ""), row))
        elif key.startswith("normal_"):
            for k in VIEWS:
                ang = _angle(s.views.normals[k], c_state.views.normals[k])
                rows.append((f"view {k} normals: all off | {label} alone | angle (dark = 10 deg)",
                             [_normal_rgb(c_state.views.normals[k]), _normal_rgb(s.views.normals[k]),
                              1 - (ang / 10).clamp(0, 1)]))
        else:
            with torch.no_grad():
                if key == "blur":
                    a_render = render_rgba(s.mesh, side)
                    for k in range(2):
                        diff = ((a_render[k, ..., :3] - c_colour_render[k, ..., :3]).abs() * 4).clamp(0, 1)
                        rows.append((f"{'front (input view)' if k == 0 else 'side (azimuth 90)'}: all off | {label} alone | |diff| x4",
                                     [c_colour_render[k], a_render[k], 1 - diff]))
                else:
                    a_normals = render_normals(s.mesh, side)
                    for k in range(2):
                        ang = _angle(a_normals[k], c_normals_render[k])
                        sil = (a_normals[k].norm(dim=-1) > 0.5).float() - (c_normals_render[k].norm(dim=-1) > 0.5).float()
                        outline = torch.stack([1 - sil.clamp(0, 1), 1 - sil.abs(), 1 + sil.clamp(-1, 0)], -1)
                        rows.append((f"{'front (input view)' if k == 0 else 'side (azimuth 90)'}: all off | "
                                     f"{label} alone | normal angle (dark = 20 deg) | silhouette lost red, gained blue",
                                     [_normal_rgb(c_normals_render[k]), _normal_rgb(a_normals[k]),
                                      1 - (ang / 20).clamp(0, 1), outline]))
        _figure(rows, out_dir / f"simulated_{key}.png")

    # MV alpha alone (every defect off): exact coverage against thresholding the background
    rows = []
    for k in VIEWS:
        cover = c_info["mv_clean_images"][k, ..., 3]
        alpha = c_state.views.alpha[k]
        rows.append((f"view {k}: exact coverage | alpha from the white background | |diff| x4 (dark = large)",
                     [cover, alpha, 1 - ((alpha - cover).abs() * 4).clamp(0, 1)]))
    _figure(rows, out_dir / "simulated_mv_alpha.png")


if __name__ == "__main__":
    main()
