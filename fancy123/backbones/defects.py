"""Seeded simulations of a backbone's initial mesh (SPEC section 5); the MV-image defects are
in :mod:`.view_defects`.

* :func:`defect_rng`: one independent random stream per named defect and object;
* :func:`winding_number_remesh`: a new, closed triangulation of the true surface;
* :func:`smooth_geometry`: loss of fine relief (volume kept);
* :func:`flatten_depth`: depth compressed along the input view axis;
* :func:`distort_vertices`: a smooth squeeze and bulge;
* :func:`transfer_colors` + :func:`blur_colors`: vertex colours from the true texture,
  low-pass filtered over the mesh (LRM blur).
"""
from __future__ import annotations

import hashlib
import math

import igl
import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from skimage.measure import marching_cubes

from ..state import Mesh

# Marching-cubes faces per unit area per voxel^-2 (measured 2.3-2.9 on GSO scans).
MC_FACES_PER_AREA = 2.6


# -- seeding -----------------------------------------------------------------------------------

def _key(text: str) -> int:
    """A stable 64-bit integer of a string (Python's ``hash`` is salted per process)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def defect_rng(seed: int, object_name: str, defect: str) -> np.random.Generator:
    """The random stream of one named defect of one object: ``numpy`` PCG64 seeded by
    ``SeedSequence([seed, key(object_name), key(defect)])``. Streams of different defects
    are independent, so switching one defect off or resizing it draws nothing different
    for any other."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), _key(object_name), _key(defect)]))


# -- re-meshing and distortion ----------------------------------------------------------------

def winding_number_remesh(vertices: np.ndarray, faces: np.ndarray, target_faces: int,
                          extent: float = 1.0, stride: int = 4) -> tuple[np.ndarray, np.ndarray, int]:
    """A closed new triangulation of a (possibly open) surface: marching cubes at 0.5 of its
    generalised winding number (libigl ``fast_winding_number``) on a grid over
    ``[-extent, extent]^3`` (padded by two voxels so touching surfaces stay closed).

    The voxel size is chosen from the surface area so the face count lands near
    ``target_faces``. The winding number is evaluated exactly only in a narrow band (coarse
    cells, ``stride`` voxels wide, that the surface passes through); elsewhere it is trilinearly interpolated
    from the exact coarse-node values, which lies on the right side of 0.5 there.

    vertices: (V, 3) float; faces: (F, 3) int. Returns (vertices (V', 3) float32,
    faces (F', 3) int64 counter-clockwise seen from outside, grid resolution per axis).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    area = 0.5 * float(igl.doublearea(v, f).sum())
    h = math.sqrt(MC_FACES_PER_AREA * area / max(int(target_faces), 100))
    cells = max(2, math.ceil((2 * extent + 4 * h) / (h * stride)))  # coarse cells per axis
    n = cells * stride + 1
    half = 0.5 * (n - 1) * h
    axis = np.linspace(-half, half, n)
    ca = axis[::stride]
    nc = ca.shape[0]
    coarse_pts = np.stack(np.meshgrid(ca, ca, ca, indexing="ij"), -1).reshape(-1, 3)
    coarse = igl.fast_winding_number(v, f, coarse_pts).reshape(nc, nc, nc).astype(np.float32)
    fine = F.interpolate(torch.from_numpy(coarse)[None, None], size=(n, n, n), mode="trilinear",
                         align_corners=True)[0, 0].numpy()
    # narrow band: the coarse cells the surface passes through. Coarse nodes hold exact values
    # and a cell without surface has all corners on one side of 0.5, so interpolation is safe
    # there. Triangles of a copy subdivided below one cell span at most 2 cells per axis, so
    # the 8 corner combinations of their bounding boxes' cells cover them exactly.
    hc = h * stride
    sv, sf = trimesh.remesh.subdivide_to_size(v, f, max_edge=0.9 * hc, max_iter=30)
    tri = sv[sf]
    lo = np.clip(np.floor((tri.min(1) + half) / hc).astype(np.int64), 0, cells - 1)
    hi = np.clip(np.floor((tri.max(1) + half) / hc).astype(np.int64), 0, cells - 1)
    band = np.zeros((cells, cells, cells), dtype=bool)
    for cx in (lo[:, 0], hi[:, 0]):
        for cy in (lo[:, 1], hi[:, 1]):
            for cz in (lo[:, 2], hi[:, 2]):
                band[cx, cy, cz] = True
    node = torch.from_numpy(band)[None, None].float()
    node = node.repeat_interleave(stride, 2).repeat_interleave(stride, 3).repeat_interleave(stride, 4)
    # node i is a corner of cells (i - 1) // stride and i // stride: max over the padded pair
    node = F.max_pool3d(F.pad(node, (1, 1, 1, 1, 1, 1)), 2, stride=1)[0, 0].numpy() > 0
    idx = np.nonzero(node)
    pts = np.stack([axis[idx[0]], axis[idx[1]], axis[idx[2]]], -1)
    fine[idx] = igl.fast_winding_number(v, f, pts)
    mv, mf, _, _ = marching_cubes(fine, 0.5, spacing=(h, h, h))
    mv = (mv - half).astype(np.float32)
    mf = mf.astype(np.int64)
    # skimage's winding is not fixed relative to inside/outside: orient by signed volume
    tri = mv[mf].astype(np.float64)
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    if vol < 0:
        mf = mf[:, ::-1].copy()
    return mv, mf, n


def distort_vertices(vertices: torch.Tensor, amount: float, rng: np.random.Generator) -> torch.Tensor:
    """A smooth, seeded, relative deformation of an object of bounding radius ~1.

    ``x`` (across the input view) is squeezed by the factor ``1 - amount``; then a bulge
    pushes the surface outward by up to ``amount`` (radially) around a random direction
    (Gaussian falloff of width 0.5 in units of the bounding radius). 0 returns the input.

    vertices: (V, 3) float. Returns (V, 3)."""
    if amount == 0:
        return vertices
    out = vertices.clone()
    out[:, 0] = out[:, 0] * (1 - amount)
    u = rng.standard_normal(3)
    u = torch.from_numpy(u / max(float(np.linalg.norm(u)), 1e-12)).to(vertices)
    radius = vertices.norm(dim=-1).max().clamp_min(1e-12)
    p = vertices / radius
    bump = torch.exp(-((p - 0.8 * u) ** 2).sum(-1) / (2 * 0.5 ** 2))
    out = out + amount * radius * bump[:, None] * F.normalize(p, dim=-1, eps=1e-12)
    return out


def flatten_depth(vertices: torch.Tensor, amount: float, view_dir: torch.Tensor) -> torch.Tensor:
    """Depth compressed along the input view axis, as LRMs guess too little depth from one
    picture: the component along ``view_dir`` (from the object toward the input camera) is
    scaled by ``1 - amount`` about the centre of its range. 0 returns the input.

    vertices: (V, 3) float; view_dir: (3,). Returns (V, 3)."""
    if amount == 0:
        return vertices
    a = F.normalize(view_dir.to(vertices), dim=0)
    depth = vertices @ a
    centre = 0.5 * (depth.min() + depth.max())
    return vertices - amount * (depth - centre)[:, None] * a


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume of a closed, outward-oriented triangle mesh (sum of signed tetrahedra)."""
    t = vertices[faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


# implicit steps of geometry smoothing (more = closer to a Gaussian; one factorisation)
SMOOTH_STEPS = 3


def smooth_geometry(vertices: torch.Tensor, faces: torch.Tensor, sigma: float) -> torch.Tensor:
    """Loss of fine relief: vertex positions low-passed over the mesh, volume kept.

    Implicit (backward Euler) diffusion with the umbrella Laplacian, in ``SMOOTH_STEPS``
    steps that together approximate a Gaussian of std ``sigma`` along the surface (world
    units; objects have bounding radius 1), using the same step-to-sigma relation as
    :func:`blur_colors` (``sum of steps = 2 sigma^2 / mean(edge^2)``). Each step solves
    ``(D + s (D - A)) x' = D x`` (SPD; degree matrix D, adjacency A) with one sparse LU
    factorisation (scipy SuperLU). Diffusion shrinks curved parts, so the result is scaled
    about its centroid back to the original enclosed volume. 0 returns the input.

    vertices: (V, 3) float; faces: (F, 3) int64 of a closed mesh. Returns (V, 3)."""
    if sigma <= 0:
        return vertices
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from ..unprojection import mesh_graph

    v0 = vertices.detach().cpu().double().numpy()
    f = faces.cpu().numpy()
    graph = mesh_graph(faces, v0.shape[0]).astype(np.float64)
    deg = np.asarray(graph.sum(1)).ravel().clip(1, None)
    e = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edge2 = float(np.square(v0[e[:, 0]] - v0[e[:, 1]]).sum(-1).mean())
    step = 2 * sigma ** 2 / max(edge2, 1e-20) / SMOOTH_STEPS
    d = sp.diags(deg)
    lu = splu(((1 + step) * d - step * graph).tocsc())
    x = v0
    for _ in range(SMOOTH_STEPS):
        x = lu.solve(deg[:, None] * x)
    before, after = signed_volume(v0, f), signed_volume(x, f)
    if before > 0 and after > 0:
        centre = x.mean(0)
        x = centre + (x - centre) * (before / after) ** (1 / 3)
    return torch.from_numpy(x).to(vertices)


# -- colours ------------------------------------------------------------------------------------

def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (P, 3) of points p on triangles (a, b, c), each (P, 3)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00 = (v0 * v0).sum(-1)
    d01 = (v0 * v1).sum(-1)
    d11 = (v1 * v1).sum(-1)
    d20 = (v2 * v0).sum(-1)
    d21 = (v2 * v1).sum(-1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 1e-30
    den = np.where(ok, den, 1.0)
    l1 = np.where(ok, (d11 * d20 - d01 * d21) / den, 1 / 3)
    l2 = np.where(ok, (d00 * d21 - d01 * d20) / den, 1 / 3)
    bary = np.stack([1 - l1 - l2, l1, l2], -1)
    return np.clip(bary, 0, 1) / np.clip(bary, 0, 1).sum(-1, keepdims=True).clip(1e-12)


def sample_texture(texture: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Bilinear texture lookup. texture: (Ht, Wt, 3), row 0 = top; uv: (P, 2), origin
    bottom-left, wrapped into [0, 1). Returns (P, 3)."""
    uv = torch.remainder(uv, 1.0)
    grid = torch.stack([2 * uv[:, 0] - 1, 1 - 2 * uv[:, 1]], -1)[None, None].to(texture)
    out = F.grid_sample(texture.permute(2, 0, 1)[None], grid, mode="bilinear", padding_mode="border",
                        align_corners=False)
    return out[0, :, 0].T


def transfer_colors(source: Mesh, points: np.ndarray) -> torch.Tensor:
    """Colours (P, 3) of ``source`` (textured or vertex-coloured) at its closest surface point
    to each of ``points`` (P, 3), by barycentric interpolation of UVs (or colours)."""
    v = source.vertices.detach().cpu().double().numpy()
    f = source.faces.cpu().numpy()
    p = np.ascontiguousarray(points, dtype=np.float64)
    _, fid, closest = igl.point_mesh_squared_distance(p, v, f)
    tri = f[fid]
    bary = torch.from_numpy(_barycentric(closest, v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])).float()
    tri = torch.from_numpy(tri)
    if source.uv is not None and source.texture is not None:
        uv = source.uv.detach().cpu().float()
        return sample_texture(source.texture.detach().cpu().float(), (uv[tri] * bary[..., None]).sum(1))
    if source.vertex_colors is not None:
        return (source.vertex_colors.detach().cpu().float()[tri] * bary[..., None]).sum(1)
    return torch.full((p.shape[0], 3), 0.7)


def blur_colors(colors: torch.Tensor, vertices: torch.Tensor, faces: torch.Tensor, sigma: float) -> torch.Tensor:
    """Low-pass vertex colours over the mesh: approximately a Gaussian of standard deviation
    ``sigma`` (world units; objects have bounding radius 1) along the surface.

    Runs k explicit steps ``c <- (1 - lam) c + lam mean(neighbours)``; each spreads colour by
    a variance of about ``lam * mean(edge^2)`` over the surface's two directions, so
    ``k lam = 2 sigma^2 / mean(edge^2)`` (lam 0.5, or one smaller step for tiny sigma).

    colors: (V, 3); vertices: (V, 3); faces: (F, 3) int64. Returns (V, 3)."""
    if sigma <= 0:
        return colors
    from ..unprojection import mesh_graph

    graph = mesh_graph(faces, vertices.shape[0])
    deg = np.asarray(graph.sum(1)).reshape(-1, 1).clip(1, None)
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edge2 = float((vertices[e[:, 0]] - vertices[e[:, 1]]).square().sum(-1).mean())
    total = 2 * sigma ** 2 / max(edge2, 1e-20)
    lam = 0.5 if total >= 0.5 else total
    steps = max(1, round(total / lam))
    c = colors.detach().cpu().double().numpy()
    for _ in range(steps):
        c = (1 - lam) * c + lam * (graph @ c) / deg
    return torch.from_numpy(c).to(colors)
