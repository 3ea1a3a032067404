"""Save docs/img/render_instantmesh_views.png: the bundled object at InstantMesh's 6 views
(3 rows x 2 columns, RGBA composited on white)."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from fancy123 import paths
from fancy123.conventions import get_convention
from fancy123.io.mesh import load_gso_object
from fancy123.render import render_rgba


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--object", type=Path, default=paths.EXAMPLE_OBJECT)
    ap.add_argument("--out", type=Path, default=paths.REPO_ROOT / "docs" / "img" / "render_instantmesh_views.png")
    args = ap.parse_args()
    conv = get_convention("instantmesh")
    img = render_rgba(load_gso_object(args.object), conv.mv_cameras(), background=conv.background)
    rows, cols = conv.grid
    n, h, w, _ = img.shape
    grid = img[..., :3].detach().cpu().numpy().reshape(rows, cols, h, w, 3).transpose(0, 2, 1, 3, 4)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray((grid.reshape(rows * h, cols * w, 3) * 255 + 0.5).clip(0, 255).astype(np.uint8)).save(args.out)
    print(args.out)


if __name__ == "__main__":
    main()
