"""Geometry metrics: Chamfer distance and F-score between two meshes (paper protocol).

Protocol (Fancy123 Sec. 5, after InstantMesh): each mesh is normalised by its OWN axis-aligned
bounding box into [-1, 1] (box centre to the origin, uniform scale so the box's largest side
is 2; the other sides keep their proportions, so they lie inside [-1, 1]). Then ``n`` points
are sampled on each surface (uniform by area, seeded; the two meshes use different random
streams so a mesh against itself is not a trivial zero), and nearest neighbours are found
with ``scipy.spatial.cKDTree``.

Chamfer definition. InstantMesh did not release its evaluation code. The numbers quoted
(InstantMesh CD 0.0153 with F-score@0.2 = 0.9035 on [-1, 1] meshes) rule out a mean of plain
Euclidean distances: ~10 % of points farther than 0.2 alone would give >= 0.02 per direction.
They fit the squared-L2 convention of pytorch3d / kaolin ``chamfer_distance``, which this
line of work (CRM, Unique3D, InstantMesh-style LRMs) uses::

    CD = mean_p min_q |p - q|^2  +  mean_q min_p |q - p|^2      (sum of both directions)

``squared=False`` gives the same sum with plain distances (the "Chamfer-L1"-like variant of
e.g. SyncDreamer, which halves it; we do not halve). F-score@tau uses plain distances:
precision = fraction of predicted points within tau of the target points, recall = the
converse, F = 2PR / (P + R) (0 when both are 0).
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..state import Mesh


def normalize_to_cube(vertices: np.ndarray) -> np.ndarray:
    """(V, 3) vertices -> (V, 3) float64: bounding-box centre at 0, largest box side = 2."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    side = float((hi - lo).max())
    if side <= 0:
        raise ValueError("cannot normalise a mesh whose bounding box is a point")
    return (v - (lo + hi) / 2) * (2.0 / side)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniform on the surface: faces chosen by area, then uniform barycentrics.

    Args:
        vertices: (V, 3) float; faces: (F, 3) int.
    Returns:
        (n, 3) float64 points.
    """
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise ValueError("cannot sample a mesh with zero surface area")
    cdf = np.cumsum(area)
    face = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(area) - 1)
    u, w = rng.random(n), rng.random(n)
    # sqrt trick: (1 - sqrt(u), sqrt(u)(1 - w), sqrt(u) w) is uniform on the triangle.
    su = np.sqrt(u)
    b0, b1, b2 = 1 - su, su * (1 - w), su * w
    t = tri[face]
    return b0[:, None] * t[:, 0] + b1[:, None] * t[:, 1] + b2[:, None] * t[:, 2]


def _mesh_points(mesh: Mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    v = mesh.vertices.detach().cpu().numpy() if isinstance(mesh.vertices, torch.Tensor) else mesh.vertices
    f = mesh.faces.detach().cpu().numpy() if isinstance(mesh.faces, torch.Tensor) else mesh.faces
    return sample_surface(normalize_to_cube(v), f, n, rng)


def geometry_digest(mesh: Mesh) -> str:
    """Digest of a mesh's geometry: the bytes (with dtype and shape) of its vertices and faces.
    Equal digests mean equal geometry; colours, UVs and texture are left out."""
    h = hashlib.blake2b(digest_size=16)
    for t in (mesh.vertices, mesh.faces):
        a = np.ascontiguousarray(t.detach().cpu().numpy() if isinstance(t, torch.Tensor) else np.asarray(t))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


# (pred digest, target digest, n, seed) -> (d_pt, d_tp): cd and fscore called one after the
# other on one geometry share one sampling and search; a few entries bound the memory.
_DISTANCES: OrderedDict = OrderedDict()
_DISTANCES_KEPT = 4


def nn_distances(pred: Mesh, target: Mesh, n: int = 100_000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-neighbour distances both ways after normalising and sampling (see module doc).
    The last few results are kept, keyed by :func:`geometry_digest` of both meshes.

    Returns:
        d_pt: (n,) distance of each predicted point to the target points;
        d_tp: (n,) distance of each target point to the predicted points.
    """
    key = (geometry_digest(pred), geometry_digest(target), int(n), int(seed))
    if key in _DISTANCES:
        _DISTANCES.move_to_end(key)
        return _DISTANCES[key]
    p = _mesh_points(pred, n, np.random.default_rng([seed, 0]))
    t = _mesh_points(target, n, np.random.default_rng([seed, 1]))
    d_pt = cKDTree(t).query(p, k=1, workers=-1)[0]
    d_tp = cKDTree(p).query(t, k=1, workers=-1)[0]
    d_pt.flags.writeable = d_tp.flags.writeable = False  # shared by later callers
    _DISTANCES[key] = (d_pt, d_tp)
    while len(_DISTANCES) > _DISTANCES_KEPT:
        _DISTANCES.popitem(last=False)
    return d_pt, d_tp


def _chamfer(d_pt: np.ndarray, d_tp: np.ndarray, squared: bool) -> float:
    if squared:
        return float(np.mean(d_pt ** 2) + np.mean(d_tp ** 2))
    return float(np.mean(d_pt) + np.mean(d_tp))


def _fscore(d_pt: np.ndarray, d_tp: np.ndarray, threshold: float) -> float:
    precision = float(np.mean(d_pt < threshold))
    recall = float(np.mean(d_tp < threshold))
    return 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)


def chamfer_distance(pred: Mesh, target: Mesh, n: int = 100_000, seed: int = 0, squared: bool = True) -> float:
    """Chamfer distance on [-1, 1]-normalised meshes (squared-L2, both directions summed)."""
    return _chamfer(*nn_distances(pred, target, n, seed), squared)


def fscore(pred: Mesh, target: Mesh, threshold: float = 0.2, n: int = 100_000, seed: int = 0) -> float:
    """F-score at ``threshold`` (plain distance, in the [-1, 1] frame) on normalised meshes."""
    return _fscore(*nn_distances(pred, target, n, seed), threshold)


def geometry_metrics(pred: Mesh, target: Mesh, threshold: float = 0.2, n: int = 100_000, seed: int = 0,
                     squared: bool = True) -> dict[str, float]:
    """Both metrics from one sampling: ``{"cd": ..., "fscore": ...}`` (same values as the
    separate functions with the same arguments)."""
    d_pt, d_tp = nn_distances(pred, target, n, seed)
    return {"cd": _chamfer(d_pt, d_tp, squared), "fscore": _fscore(d_pt, d_tp, threshold)}


chamfer_distance.kind = "geometry"
fscore.kind = "geometry"
# both take the protocol's ``n`` (eval.samples) and ``seed`` as keywords
chamfer_distance.sampled = True
fscore.sampled = True

METRICS = {"cd": chamfer_distance, "fscore": fscore}
