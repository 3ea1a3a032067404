"""Before/after normal renders of the ``geometry`` enhancer for docs/results.md.

    python docs/scripts/geometry_pictures.py [--objects a,b,c] [--out docs/img/geometry_normals.png]

Per object (a row), at MV view 1 of the simulated backbone (InstantMesh, azimuth 90, elevation
-10) and at one protocol view the backbone never shows (elevation 30, azimuth 180): the target
normal map the stage sees (MV view only), the backbone's mesh, the mesh after ``geometry`` at
its defaults, and the ground truth. Normals are drawn as ``(n + 1) / 2`` in camera axes.
"""
from __future__ import annotations

from fancy123.runtime import tune_process

tune_process()

import argparse
import copy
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
from fancy123.enhancers.geometry import geometry_enhancer
from fancy123.render import render_normals

TILE = 200
OBJECTS = "TWIST_SHAPE,Cole_Hardware_Mug_Classic_Blue,3D_Dollhouse_Sink"
COLUMNS = ("target normal map (MV 1)", "backbone (MV 1)", "geometry (MV 1)", "ground truth (MV 1)",
           "backbone (el 30, az 180)", "geometry (el 30, az 180)", "ground truth (el 30, az 180)")


def tile(world: torch.Tensor, cam: Cameras) -> np.ndarray:
    """(1, H, W, 3) world normals -> (TILE, TILE, 3) uint8, camera axes, white background."""
    n = world[0] @ cam.world_to_cam[0, :3, :3].T.to(world)
    img = torch.where(world[0].norm(dim=-1, keepdim=True) > 0.5, (n + 1) / 2, torch.ones_like(n))
    img = torch.nn.functional.interpolate(img.permute(2, 0, 1)[None].float(), size=(TILE, TILE), mode="area")[0]
    return (img.permute(1, 2, 0).clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", default=OBJECTS)
    ap.add_argument("--out", type=Path, default=paths.REPO_ROOT / "docs" / "img" / "geometry_normals.png")
    args = ap.parse_args()
    ctx = StageContext(progress=False)
    conv = get_convention("instantmesh")
    side = Cameras.from_orbit([30.0], [180.0], conv.input_distance, 2 * TILE, fov_y_deg=conv.input_fov_y_deg)
    names = args.objects.split(",")
    canvas = Image.new("RGB", (TILE * len(COLUMNS), 20 + TILE * len(names)), "white")
    draw = ImageDraw.Draw(canvas)
    for c, label in enumerate(COLUMNS):
        draw.text((c * TILE + 4, 4), label, fill=(0, 0, 0))
    for r, name in enumerate(names):
        run = simulated_backbone(SimulatedBackboneConfig(object=str(paths.gso_root() / name)), ctx)
        state = run.state
        before = state.mesh
        after = geometry_enhancer(copy.deepcopy(state), None, ctx).mesh
        mv = state.views.cameras[1:2]
        with torch.no_grad():
            tiles = [tile(state.views.normals[1:2], mv)]
            tiles += [tile(render_normals(m, mv), mv) for m in (before, after, run.ground_truth)]
            tiles += [tile(render_normals(m, side), side) for m in (before, after, run.ground_truth)]
        for c, t in enumerate(tiles):
            canvas.paste(Image.fromarray(t), (c * TILE, 20 + r * TILE))
        draw.text((4, 20 + r * TILE + TILE - 14), name, fill=(0, 0, 0))
        print(name, flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
