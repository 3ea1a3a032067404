"""Import mode: SF3D's sample folder (``<outputs>/<sample>/``) as the first state.

Reads ``mesh.glb`` (UV texture from the PBR base colour; the normal map is not used) in SF3D's
exported frame, a views file when present, and the input picture (``input=``, else the
sample's RGBA ``input.png``).
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from fancy123.backbones.mesh import to_project_frame
from fancy123.backbones.views_file import has_views, read_views
from fancy123.components import RunResult, StageContext
from fancy123.config import validate
from fancy123.io.images import load_input_image
from fancy123.io.mesh import load_mesh
from fancy123.state import InputError, State

from . import SF3DConfig
from .convention import SF3D

TOOL = "SF3D"


def sf3d_backbone(cfg: SF3DConfig | Mapping, ctx: StageContext) -> RunResult:
    """The sample's mesh in the project frame, a views file's views when there, and the input
    image. ``cfg``: the settings (a mapping is checked and completed with the defaults)."""
    cfg = cfg if isinstance(cfg, SF3DConfig) else validate(cfg, SF3DConfig, "backbone")
    if cfg.run:
        from .runner import generate
        outputs = generate(cfg, ctx)
    elif not cfg.outputs:
        raise InputError("backbone=sf3d needs backbone.outputs=DIR (the --output-dir SF3D's run.py wrote) "
                         "or backbone.run=true")
    else:
        outputs = Path(cfg.outputs)
    folder = outputs / cfg.sample
    if not folder.is_dir():
        raise InputError(f"{folder}: no such sample folder; SF3D's run.py writes <output-dir>/<idx>/ for its "
                         f"idx-th input (set backbone.sample)")
    glb = folder / "mesh.glb"
    if not glb.is_file():
        raise InputError(f"{folder}: no mesh.glb; SF3D's run.py writes <output-dir>/<idx>/mesh.glb")
    conv = SF3D
    mesh = to_project_frame(load_mesh(glb), conv.mesh_matrix())
    if mesh.vertex_colors is None and mesh.texture is None:
        mesh = mesh.with_(vertex_colors=torch.full_like(mesh.vertices, 0.7))
    backbone_frame = np.eye(4)
    backbone_frame[:3, :3] = np.linalg.inv(conv.mesh_matrix())  # project -> SF3D's file frame
    use_views = cfg.views if cfg.views is not None else has_views(folder)
    views = read_views(folder, TOOL) if use_views else None
    picture = cfg.input or (folder / "input.png")
    if not cfg.input and not Path(picture).is_file():
        raise InputError(f"backbone=sf3d needs input=IMAGE (the RGBA picture) or {picture} (SF3D's run.py saves it)")
    image = load_input_image(picture, res=cfg.input_res, foreground_ratio=conv.foreground_ratio,
                             background_removal=cfg.input_background_removal,
                             background_model=cfg.input_background_model)
    state = State(input_image=image, mesh=mesh, convention=conv.name, views=views, backbone_frame=backbone_frame)
    return RunResult(state=state.to(ctx.device))
