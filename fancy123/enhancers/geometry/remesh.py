"""Isotropic remeshing between optimisation rounds, attribute transfer and mesh-quality checks.

Remeshing is gpytoolbox's ``remesh_botsch`` (Botsch and Kobbelt 2004: split edges longer than
4/3 h, collapse edges shorter than 4/5 h, flip toward valence 6, tangential smoothing, projection
back onto the surface), which keeps edge lengths near one target h and removes slivers and folds
the optimisation made. It needs an edge-manifold mesh; other meshes are left as they are.
Per-vertex attributes (colours) follow by barycentric interpolation at the nearest surface point
of the mesh before remeshing (libigl's AABB ``point_mesh_squared_distance``).
On 50k faces (2 cores): remesh_botsch 0.4-0.9 s (1-3 passes), pymeshlab's isotropic explicit
remeshing 2.9 s (3 passes); nearest points for 25k vertices: libigl 0.13 s, trimesh 3.2 s
(``docs/geometry.md``, "Library choice").
"""
from __future__ import annotations

import logging
import math

import igl
import numpy as np

log = logging.getLogger(__name__)


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    return float(igl.doublearea(vertices, faces).sum() / 2)


def target_edge_length(vertices: np.ndarray, faces: np.ndarray, target_faces: int) -> float:
    """Edge length h of an equilateral triangulation of the surface with ``target_faces`` faces
    (area of one triangle: sqrt(3)/4 h^2)."""
    return math.sqrt(4 * surface_area(vertices, faces) / (math.sqrt(3) * max(target_faces, 1)))


def is_edge_manifold(faces: np.ndarray) -> bool:
    """Every edge in at most two faces, and consistently oriented (no directed edge twice)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 0).astype(np.int64)
    key = e[:, 0] * (int(faces.max()) + 1) + e[:, 1]
    if np.unique(key).size != key.size:
        return False
    return bool(igl.is_edge_manifold(np.ascontiguousarray(faces, dtype=np.int64))[0])


def remesh(vertices: np.ndarray, faces: np.ndarray, edge_length: float, iterations: int = 3
           ) -> tuple[np.ndarray, np.ndarray] | None:
    """Isotropic remesh of (V, 3) float64 ``vertices``, (F, 3) int ``faces`` toward ``edge_length``;
    None when the mesh is not edge-manifold (remeshing would be undefined) or the result is empty."""
    import gpytoolbox

    f = np.ascontiguousarray(faces, dtype=np.int32)
    if not is_edge_manifold(f):
        return None
    v2, f2 = gpytoolbox.remesh_botsch(np.ascontiguousarray(vertices, dtype=np.float64), f, int(iterations),
                                      float(edge_length), True)
    if f2.shape[0] == 0 or not np.isfinite(v2).all():
        return None
    # remesh_botsch can leave vertices that no face uses (collapsed edges): drop them
    used = np.zeros(v2.shape[0], dtype=bool)
    used[f2.reshape(-1)] = True
    if not used.all():
        new_id = np.cumsum(used) - 1
        v2, f2 = v2[used], new_id[f2]
    return v2, f2.astype(np.int64)


def transfer_attributes(src_vertices: np.ndarray, src_faces: np.ndarray, attributes: np.ndarray,
                        points: np.ndarray) -> np.ndarray:
    """Attributes (V_src, C) of a source mesh read at its nearest surface point to each of
    ``points`` (P, 3), barycentrically interpolated: (P, C) float64."""
    sf = np.ascontiguousarray(src_faces, dtype=np.int64)
    sv = np.ascontiguousarray(src_vertices, dtype=np.float64)
    _, face, closest = igl.point_mesh_squared_distance(np.ascontiguousarray(points, dtype=np.float64), sv, sf)
    tri = sf[face]
    bary = igl.barycentric_coordinates(closest, sv[tri[:, 0]], sv[tri[:, 1]], sv[tri[:, 2]])
    bary = np.clip(np.nan_to_num(bary, nan=1 / 3), 0, 1)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-12)
    return np.einsum("pk,pkc->pc", bary, attributes[tri])


def mesh_quality(vertices: np.ndarray, faces: np.ndarray, fold_deg: float = 150.0) -> dict[str, float]:
    """Shape measures: edge-length spread (min, max, relative to the mean), share of collapsed
    faces (area < 1e-6 of the mean) and of folded edges (adjacent face normals more than
    ``fold_deg`` apart: a self-fold or a flipped face)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    lengths = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    mean = float(lengths.mean()) or 1.0
    area = igl.doublearea(v, f) / 2
    c = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-30)
    # pairs of faces sharing an edge: sort each undirected edge and match equal keys
    und = np.sort(e, axis=1)
    key = und[:, 0] * v.shape[0] + und[:, 1]
    order = np.argsort(key, kind="stable")
    k = key[order]
    face_of = np.tile(np.arange(f.shape[0]), 3)[order]
    same = np.nonzero(k[1:] == k[:-1])[0]
    cos = (n[face_of[same]] * n[face_of[same + 1]]).sum(1)
    folded = float((cos < math.cos(math.radians(fold_deg))).mean()) if same.size else 0.0
    return {"edge_min_rel": float(lengths.min()) / mean, "edge_max_rel": float(lengths.max()) / mean,
            "edge_mean": mean, "collapsed_faces": float((area < 1e-6 * float(area.mean())).mean()),
            "folded_edges": folded}
