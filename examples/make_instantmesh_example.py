"""Write the bundled object in InstantMesh's on-disk layout, for `backbone=mesh` demos and tests.

These files are NOT InstantMesh outputs: they are renders of the ground-truth scan and its
mesh, laid out exactly as InstantMesh's `run.py` writes its own (SPEC section 3,
BACKBONES.md): `images/<name>.png` = 6 tiles of 320^2 in a 640 x 960 RGB PNG (3 rows x 2
columns, row-major, white background, Zero123++ v1.2 views), `meshes/<name>.obj` = vertex-
coloured OBJ in InstantMesh's mirrored file frame (x, y, -z of its Z-up frame, reversed
winding), and `input.png` = the RGBA input picture.

    python examples/make_instantmesh_example.py [--out examples/instantmesh]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import trimesh

from fancy123.conventions import get_convention
from fancy123.io import load_gso_object
from fancy123.io.images import merge_grid, save_image
from fancy123.io.atomic import atomic_write
from fancy123.paths import EXAMPLE_OBJECT
from fancy123.render import render_rgba


def vertex_colors_from_texture(mesh) -> torch.Tensor:
    """Bilinear texture lookup at each vertex's UV (V, 3)."""
    uv = mesh.uv * 2 - 1
    grid = torch.stack([uv[:, 0], -uv[:, 1]], -1)[None, None]  # UV origin bottom-left, image row 0 top
    tex = mesh.texture.permute(2, 0, 1)[None]
    return torch.nn.functional.grid_sample(tex, grid, align_corners=False)[0, :, 0].T


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--object", type=Path, default=EXAMPLE_OBJECT)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "instantmesh")
    ap.add_argument("--name", default="lion")
    args = ap.parse_args()
    conv = get_convention("instantmesh")
    gt = load_gso_object(args.object)
    with torch.no_grad():
        views = render_rgba(gt, conv.mv_cameras(), background=conv.background)
        inp = render_rgba(gt, conv.input_cameras(0.0, 0.0, res=512), background=(1, 1, 1))[0]
    save_image(merge_grid(views[..., :3], *conv.grid), args.out / "images" / f"{args.name}.png")
    rgb = inp[..., :3]
    a = inp[..., 3:]
    # Straight alpha: un-composite the white background where the pixel is partly covered.
    straight = torch.where(a > 1e-4, (rgb - (1 - a)) / a.clamp_min(1e-4), torch.zeros_like(rgb)).clamp(0, 1)
    save_image(torch.cat([straight, a], -1), args.out / "input.png")
    m = torch.tensor(conv.mesh_matrix(), dtype=torch.float32)
    file_vertices = gt.vertices @ torch.linalg.inv(m).T  # project -> InstantMesh's file frame
    colors = (vertex_colors_from_texture(gt).clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8)
    tm = trimesh.Trimesh(file_vertices.numpy(), gt.faces.flip(-1).numpy(), vertex_colors=colors, process=False)
    path = args.out / "meshes" / f"{args.name}.obj"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text(trimesh.exchange.obj.export_obj(tm, include_color=True, include_texture=False))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
