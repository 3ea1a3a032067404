"""Triangle ids by ray casting (trimesh + embree), to check and benchmark the
rasterizer: one ray per pixel centre, from the near plane to the far plane."""
from __future__ import annotations

import numpy as np
import torch

from ..cameras import Cameras


def pixel_rays(cameras: Cameras) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and directions (N, H*W, 3) float64 through every pixel centre (row-major,
    row 0 = top), by unprojecting NDC z = -1 and z = +1; works for both camera kinds."""
    h, w = cameras.resolution
    r, c = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    x = (2 * c / w - 1).ravel()
    y = (1 - 2 * r / h).ravel()
    inv = np.linalg.inv(cameras.full_matrix.detach().double().cpu().numpy())  # (N, 4, 4)
    ones = np.ones_like(x)

    def unproject(z):
        p = np.stack([x, y, z * ones, ones], -1) @ inv.transpose(0, 2, 1)
        return p[..., :3] / p[..., 3:]

    near, far = unproject(-1.0), unproject(1.0)
    return near, far - near


def embree_triangle_ids(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras) -> np.ndarray:
    """(N, H, W) int64 id of the first triangle hit through each pixel centre, -1 for none."""
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    tm = trimesh.Trimesh(vertices.detach().cpu().double().numpy(), faces.detach().cpu().numpy(), process=False)
    caster = RayMeshIntersector(tm)
    origins, dirs = pixel_rays(cameras)
    h, w = cameras.resolution
    out = np.empty((len(cameras), h * w), np.int64)
    for n in range(len(cameras)):
        out[n] = caster.intersects_first(origins[n], dirs[n])
    return out.reshape(len(cameras), h, w)


def id_agreement(ids: np.ndarray, ref: np.ndarray) -> float:
    """Fraction of pixels that are foreground in either image whose ids are equal."""
    fg = (ids >= 0) | (ref >= 0)
    return float((ids[fg] == ref[fg]).mean()) if fg.any() else 1.0
