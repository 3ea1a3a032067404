"""Mesh files: OBJ/GLB/GLTF/PLY in, GLB/OBJ/PLY out (through trimesh), written atomically."""
from __future__ import annotations

import io
import logging
import os
import re
from pathlib import Path

import numpy as np
import torch
import trimesh
from PIL import Image

from ..state import InputError, Mesh
from .atomic import atomic_write

log = logging.getLogger(__name__)

MESH_SUFFIXES = {".obj", ".glb", ".gltf", ".ply", ".off", ".stl"}


def _texture_fallback(path: Path) -> Path | None:
    """A texture image beside an OBJ whose .mtl did not yield one (e.g. newline-stripped .mtl)."""
    for name in ("texture.png", "texture.jpg", "material_0.png", "texture_kd.png"):
        if (path.parent / name).exists():
            return path.parent / name
    return None


def decode_text(data: bytes, path: Path) -> str:
    """OBJ/MTL text in any encoding: UTF-8 (with or without BOM), else Latin-1, which maps every
    byte to a character (comments and names may be in any 8-bit encoding; numbers are ASCII)."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        log.info("%s: not UTF-8; read as Latin-1", path)
        return data.decode("latin-1")


class _TextResolver(trimesh.resolvers.FilePathResolver):
    """Side files of an OBJ as trimesh expects them: .mtl text re-encoded as UTF-8."""

    def get(self, name):
        data = super().get(name)
        if str(name).lower().endswith(".mtl") and isinstance(data, bytes):
            return decode_text(data, Path(name)).encode("utf-8")
        return data


_FACE_LINE = re.compile(r"^[ \t]*f[ \t]+(.*)$", re.M)
_ZERO_INDEX = re.compile(r"(?:^|\s)[+]?0+(?=/|\s|$)")
_MTLLIB = re.compile(r"^[ \t]*mtllib[ \t]+(.+?)[ \t]*$", re.M)
_MAP_KD = re.compile(r"^[ \t]*map_Kd[ \t]+(?:-\S+(?:[ \t]+[-\d.]+)*[ \t]+)*(.+?)[ \t]*$", re.M)


def _check_obj_text(text: str, path: Path) -> None:
    """Faces of three or more one-based indices and readable textures: InputError naming the line or
    the texture (a face of one or two indices is what a file cut short ends with)."""
    for m in _FACE_LINE.finditer(text):
        refs = m.group(1).split("#", 1)[0].split()
        if len(refs) < 3 and not m.group(1).rstrip().endswith("\\"):  # "\": continued on the next line
            line = text.count("\n", 0, m.start()) + 1
            raise InputError(f"{path}: line {line}: a face with {len(refs)} vertex index(es), a face needs at least "
                             "3 (is the file cut short? write it again)")
        if _ZERO_INDEX.search(m.group(1)):
            line = text.count("\n", 0, m.start()) + 1
            raise InputError(f"{path}: line {line}: face index 0; OBJ indices are one-based (1 is the first "
                             f"vertex, -1 the last), so this file was written zero-based: add 1 to every index")
    for lib in _MTLLIB.findall(text):
        mtl = path.parent / lib
        if not mtl.is_file():
            continue
        for tex_name in _MAP_KD.findall(decode_text(mtl.read_bytes(), mtl)):
            tex = mtl.parent / tex_name.replace("\\", "/")
            if not tex.is_file():
                continue  # a missing map: the fallback beside the OBJ, or the error after loading
            try:
                with Image.open(tex) as im:
                    im.load()
            except Exception as exc:
                raise InputError(f"{tex}: the texture of {path.name} ({mtl.name}: map_Kd) cannot be read "
                                 f"({type(exc).__name__}: {exc}); re-export the texture or fix map_Kd") from None


def _load_obj(path: Path):
    text = decode_text(path.read_bytes(), path)
    _check_obj_text(text, path)
    return trimesh.load(io.BytesIO(text.encode("utf-8")), file_type="obj", resolver=_TextResolver(path),
                        process=False, maintain_order=True)


def load_mesh(path: str | os.PathLike, device=None) -> Mesh:
    """Read a triangle mesh with its vertex colours or UV texture.

    Raises InputError with the file name for a missing, unreadable, empty or invalid mesh
    (OBJ: also zero-based indices and unreadable textures). OBJ text may be in any encoding.
    A scene of several parts is merged (:func:`merge_parts`).
    Colours are returned in [0, 1]; UV origin bottom-left; texture row 0 at the top.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: mesh file not found")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format {path.suffix!r} (use one of {sorted(MESH_SUFFIXES)})")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty (0 bytes); write it again")
    try:
        if path.suffix.lower() == ".obj":
            loaded = _load_obj(path)
        else:
            loaded = trimesh.load(path, process=False, maintain_order=True)
    except InputError:
        raise
    except Exception as exc:  # trimesh raises many exception types for corrupt files
        raise InputError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)] \
            if loaded.geometry else []
        if not geoms:
            raise InputError(f"{path}: the file holds no triangle mesh")
        loaded = geoms[0] if len(geoms) == 1 else merge_parts(geoms, path)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(f"{path}: the file holds no triangles (is it a mesh file?)")
    mesh = _from_trimesh(loaded, path, device)
    mesh.validate(str(path))
    return mesh


def _colour_kind(tm: trimesh.Trimesh) -> str:
    visual = tm.visual
    if isinstance(visual, trimesh.visual.TextureVisuals) and visual.uv is not None:
        return "texture"
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind in ("vertex", "face"):
        return "colour"
    return "none"


DEFAULT_GREY = 178  # uncoloured parts of a mixed scene: the mesh backbone's default grey (0.7)


def merge_parts(parts: list[trimesh.Trimesh], path: Path) -> trimesh.Trimesh:
    """One mesh from a scene's parts without losing colour: parts of one kind are concatenated
    as they are; a mix of textured and vertex/face-coloured (or uncoloured) parts becomes vertex
    colours, textures sampled at each vertex's UV (a warning says so)."""
    kinds = {_colour_kind(p) for p in parts}
    if len(kinds) == 1:
        return trimesh.util.concatenate(parts)
    log.warning("%s: parts with textures and parts with vertex colours; merged as vertex colours "
                "(textures sampled at the vertices)", path)
    coloured = []
    for part in parts:
        kind = _colour_kind(part)
        if kind == "texture":
            rgba = np.asarray(part.visual.to_color().vertex_colors, np.uint8)
        elif kind == "colour":
            rgba = np.asarray(part.visual.vertex_colors, np.uint8)
        else:
            rgba = np.full((len(part.vertices), 4), DEFAULT_GREY, np.uint8)
            rgba[:, 3] = 255
        copy = trimesh.Trimesh(part.vertices, part.faces, process=False)
        copy.visual = trimesh.visual.ColorVisuals(copy, vertex_colors=rgba)
        coloured.append(copy)
    return trimesh.util.concatenate(coloured)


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
