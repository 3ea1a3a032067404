"""The ``mesh`` backbone: a mesh and MV images produced elsewhere, read as that tool writes them.

Settings: :class:`fancy123.backbones.config.MeshBackboneConfig` (``backbone.<key>``); the input
picture is the top-level ``input``.
"""
from __future__ import annotations

from collections.abc import Mapping

import torch

from ..components import RunResult, StageContext
from ..config import validate
from ..conventions import get_convention
from ..io.images import load_input_image, load_mv_views
from ..io.mesh import load_mesh
from ..state import InputError, Mesh, State, Views
from .config import MeshBackboneConfig


def to_project_frame(mesh: Mesh, matrix) -> Mesh:
    """Apply a 3x3 frame change to the vertices; a mirror (det < 0) also flips the winding."""
    m = torch.as_tensor(matrix, dtype=mesh.vertices.dtype, device=mesh.device)
    faces = mesh.faces.flip(-1) if torch.linalg.det(m.double()) < 0 else mesh.faces
    return mesh.with_(vertices=mesh.vertices @ m.T, faces=faces)


def mesh_backbone(cfg: MeshBackboneConfig | Mapping, ctx: StageContext) -> RunResult:
    """The mesh and views the files hold, in the project frame. ``cfg``: the settings (a
    mapping of some of them is checked and completed with the defaults)."""
    cfg = cfg if isinstance(cfg, MeshBackboneConfig) else validate(cfg, MeshBackboneConfig, "backbone")
    if not cfg.mesh:
        raise InputError("backbone=mesh needs backbone.mesh=PATH (the mesh file to enhance)")
    conv = get_convention(cfg.convention)
    mesh = load_mesh(cfg.mesh)
    if cfg.frame == "convention":
        mesh = to_project_frame(mesh, conv.mesh_matrix())
    views = None
    if cfg.views:
        images = load_mv_views(cfg.views, conv)
        views = Views(images, conv.mv_cameras(res=images.shape[1]))
    if not cfg.input:
        raise InputError("backbone=mesh needs input=IMAGE (the RGBA picture the mesh was made from)")
    image = load_input_image(cfg.input, res=cfg.input_res, foreground_ratio=conv.foreground_ratio,
                             background_removal=cfg.input_background_removal,
                             background_model=cfg.input_background_model)
    if mesh.vertex_colors is None and mesh.texture is None:
        mesh = mesh.with_(vertex_colors=torch.full_like(mesh.vertices, 0.7))
    state = State(input_image=image, mesh=mesh, convention=conv.name, views=views)
    return RunResult(state=state.to(ctx.device))
