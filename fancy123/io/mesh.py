"""Mesh files: OBJ/GLB/GLTF/PLY in, GLB/OBJ/PLY out (through trimesh), written atomically."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import trimesh
from PIL import Image

from ..state import InputError, Mesh
from .atomic import atomic_write

MESH_SUFFIXES = {".obj", ".glb", ".gltf", ".ply", ".off", ".stl"}


def _texture_fallback(path: Path) -> Path | None:
    """A texture image beside an OBJ whose .mtl did not yield one (e.g. newline-stripped .mtl)."""
    for name in ("texture.png", "texture.jpg", "material_0.png", "texture_kd.png"):
        if (path.parent / name).exists():
            return path.parent / name
    return None


def load_mesh(path: str | os.PathLike, device=None) -> Mesh:
    """Read a triangle mesh with its vertex colours or UV texture.

    Raises InputError with the file name for a missing, unreadable, empty or invalid mesh.
    Colours are returned in [0, 1]; UV origin bottom-left; texture row 0 at the top.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: mesh file not found")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format {path.suffix!r} (use one of {sorted(MESH_SUFFIXES)})")
    try:
        loaded = trimesh.load(path, process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many exception types for corrupt files
        raise InputError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        if not geoms:
            raise InputError(f"{path}: the file holds no triangle mesh")
        loaded = geoms[0] if len(geoms) == 1 else trimesh.util.concatenate(geoms)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(f"{path}: the file holds no triangles")
    mesh = _from_trimesh(loaded, path, device)
    mesh.validate(str(path))
    return mesh


def _from_trimesh(tm: trimesh.Trimesh, path: Path, device) -> Mesh:
    verts = torch.as_tensor(np.asarray(tm.vertices, dtype=np.float32), device=device)
    faces = torch.as_tensor(np.asarray(tm.faces, dtype=np.int64), device=device)
    colors = uv = texture = None
    visual = tm.visual
    if isinstance(visual, trimesh.visual.TextureVisuals) and visual.uv is not None and len(visual.uv) == len(verts):
        uv = torch.as_tensor(np.asarray(visual.uv, dtype=np.float32), device=device)
        image = getattr(visual.material, "image", None)
        if image is None and hasattr(visual.material, "baseColorTexture"):
            image = visual.material.baseColorTexture
        if image is not None and max(image.size) <= 2:
            image = None  # trimesh's placeholder made from Kd when the .mtl gave no map_Kd
        if image is None and path.suffix.lower() == ".obj":
            fallback = _texture_fallback(path)
            if fallback is None:
                raise InputError(f"{path}: has UVs but its material gives no texture and no texture.png lies "
                                 f"beside it; repair the .mtl (map_Kd) or put the texture next to the .obj")
            image = Image.open(fallback)
        if image is not None:
            texture = torch.as_tensor(np.asarray(image.convert("RGB"), dtype=np.float32) / 255.0, device=device)
    elif isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "vertex":
        colors = torch.as_tensor(np.asarray(visual.vertex_colors[:, :3], dtype=np.float32) / 255.0, device=device)
    return Mesh(verts, faces, colors, uv, texture)


def to_trimesh(mesh: Mesh) -> trimesh.Trimesh:
    """A trimesh with vertex colours (or the UV texture when there are no colours)."""
    v = mesh.vertices.detach().cpu().numpy().astype(np.float64)
    f = mesh.faces.detach().cpu().numpy()
    tm = trimesh.Trimesh(v, f, process=False)
    if mesh.vertex_colors is not None:
        rgb = (mesh.vertex_colors.detach().clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
        tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=np.concatenate([rgb, np.full_like(rgb[:, :1], 255)], 1))
    elif mesh.uv is not None and mesh.texture is not None:
        img = Image.fromarray((mesh.texture.detach().clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8))
        tm.visual = trimesh.visual.TextureVisuals(uv=mesh.uv.detach().cpu().numpy(), image=img)
    return tm


def save_mesh(mesh: Mesh, path: str | os.PathLike) -> Path:
    """Write ``mesh`` as GLB, OBJ or PLY (by suffix) atomically; returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in {".glb", ".obj", ".ply"}:
        raise InputError(f"{path}: can only write .glb, .obj or .ply")
    mesh.validate(f"mesh to write to {path}")
    tm = to_trimesh(mesh)
    with atomic_write(path) as tmp:
        if suffix == ".obj":
            # trimesh writes MTL/texture side files only through export(); vertex colours go inline.
            data = trimesh.exchange.obj.export_obj(tm, include_color=True, include_texture=False)
            tmp.write_text(data)
        else:
            tm.export(tmp, file_type=suffix[1:])
    return path


def normalize_mesh(mesh: Mesh, radius: float = 1.0) -> tuple[Mesh, torch.Tensor, float]:
    """Centre the bounding box at the origin and scale so the farthest vertex is at ``radius``.

    Returns the new mesh, the centre (3,) and the scale applied (new = (old - centre) * scale)."""
    v = mesh.vertices
    centre = (v.min(0).values + v.max(0).values) / 2
    scale = radius / float((v - centre).norm(dim=-1).max().clamp_min(1e-12))
    return mesh.with_(vertices=(v - centre) * scale), centre, scale


# GSO scans are Z up; the project frame is Y up with the front (the scan's -Y side) toward +Z.
GSO_TO_PROJECT = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def load_gso_object(folder: str | os.PathLike, radius: float = 1.0, device=None) -> Mesh:
    """Load a Google Scanned Objects folder (``model.obj`` + texture), rotate it into the
    project frame and normalise it (bounding-box centre at the origin, bounding radius ``radius``)."""
    folder = Path(folder)
    obj = folder / "model.obj"
    if not obj.exists():
        raise InputError(f"{folder}: no model.obj (expected the GSO layout: model.obj, material.mtl, texture.png)")
    mesh = load_mesh(obj, device=device)
    if mesh.texture is None and mesh.vertex_colors is None:
        raise InputError(f"{obj}: loaded without colours or texture")
    mesh = mesh.with_(vertices=mesh.vertices @ GSO_TO_PROJECT.to(mesh.vertices).T)
    return normalize_mesh(mesh, radius)[0]
