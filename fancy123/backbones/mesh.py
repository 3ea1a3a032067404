"""The ``mesh`` backbone: a mesh and MV images produced elsewhere, read as that tool writes them.

Settings: :class:`fancy123.backbones.config.MeshBackboneConfig` (``backbone.<key>``); the input
picture is the top-level ``input``.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from ..components import RunResult, StageContext
from ..config import validate
from ..conventions import get_convention
from ..io.images import load_input_image, load_mv_views, load_normal_maps
from ..io.mesh import load_mesh
from ..state import InputError, Mesh, State, Views
from .config import MeshBackboneConfig


def to_project_frame(mesh: Mesh, matrix) -> Mesh:
    """Apply a 3x3 frame change to the vertices; a mirror (det < 0) also flips the winding."""
    m = torch.as_tensor(matrix, dtype=mesh.vertices.dtype, device=mesh.device)
    faces = mesh.faces.flip(-1) if torch.linalg.det(m.double()) < 0 else mesh.faces
    return mesh.with_(vertices=mesh.vertices @ m.T, faces=faces)


def to_file_frame(mesh: Mesh, affine) -> Mesh:
    """Apply a (4, 4) affine (``State.backbone_frame``: project frame -> a backbone's file frame
    and scale) to the vertices; a mirror (det < 0) flips the winding back. None: unchanged."""
    if affine is None:
        return mesh
    a = torch.as_tensor(affine, dtype=torch.float64, device=mesh.device)
    if a.shape != (4, 4):
        raise InputError(f"backbone_frame must be a (4, 4) affine, got {tuple(a.shape)}")
    lin, shift = a[:3, :3], a[:3, 3]
    vertices = (mesh.vertices.double() @ lin.T + shift).to(mesh.vertices.dtype)
    faces = mesh.faces.flip(-1) if torch.linalg.det(lin) < 0 else mesh.faces
    return mesh.with_(vertices=vertices, faces=faces)


def world_normals(normals: torch.Tensor, cameras, source) -> torch.Tensor:
    """Camera-space normal maps (N, H, W, 3) of ``cameras``' views turned into the project frame
    (``n_world = R^T n_cam`` with R the world-to-camera rotation); zeros stay zero."""
    if tuple(normals.shape[:3]) != (len(cameras), *cameras.resolution):
        raise InputError(f"{source}: normal maps are {tuple(normals.shape[:3])} (views, height, width) but the MV "
                         f"images are {(len(cameras), *cameras.resolution)}")
    rot = cameras.world_to_cam[:, :3, :3].to(normals.dtype)  # (N, 3, 3)
    return torch.einsum("nhwc,ncd->nhwd", normals, rot)


def mesh_backbone(cfg: MeshBackboneConfig | Mapping, ctx: StageContext) -> RunResult:
    """The mesh and views the files hold, in the project frame. ``cfg``: the settings (a
    mapping of some of them is checked and completed with the defaults)."""
    cfg = cfg if isinstance(cfg, MeshBackboneConfig) else validate(cfg, MeshBackboneConfig, "backbone")
    if not cfg.mesh:
        raise InputError("backbone=mesh needs backbone.mesh=PATH (the mesh file to enhance)")
    conv = get_convention(cfg.convention)
    mesh = load_mesh(cfg.mesh)
    backbone_frame = None
    if cfg.frame == "convention":
        mesh = to_project_frame(mesh, conv.mesh_matrix())
        backbone_frame = np.eye(4)
        backbone_frame[:3, :3] = np.linalg.inv(conv.mesh_matrix())  # project -> the file's frame
    views = None
    if cfg.normals and not cfg.views:
        raise InputError("backbone.normals needs backbone.views (the MV images the normal maps belong to)")
    if cfg.views:
        images = load_mv_views(cfg.views, conv)
        cameras = conv.mv_cameras(res=images.shape[1])
        normals = world_normals(load_normal_maps(cfg.normals, conv), cameras, cfg.normals) if cfg.normals else None
        views = Views(images, cameras, normals)
    if not cfg.input:
        raise InputError("backbone=mesh needs input=IMAGE (the RGBA picture the mesh was made from)")
    image = load_input_image(cfg.input, res=cfg.input_res, foreground_ratio=conv.foreground_ratio,
                             background_removal=cfg.input_background_removal,
                             background_model=cfg.input_background_model)
    if mesh.vertex_colors is None and mesh.texture is None:
        mesh = mesh.with_(vertex_colors=torch.full_like(mesh.vertices, 0.7))
    state = State(input_image=image, mesh=mesh, convention=conv.name, views=views, backbone_frame=backbone_frame)
    return RunResult(state=state.to(ctx.device))
