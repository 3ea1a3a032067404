"""Import mode: a Unique3D sample folder (one GLB, the views file when present, the input
picture) as the first state."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fancy123.backbones.mesh import to_project_frame
from fancy123.backbones.views_file import has_views, read_views
from fancy123.components import RunResult, StageContext
from fancy123.config import validate
from fancy123.io.images import load_input_image
from fancy123.io.mesh import load_mesh
from fancy123.state import InputError, State

from . import Unique3DConfig, sample_folder
from .convention import UNIQUE3D, linear_to_srgb

TOOL = "Unique3D"
INPUT_NAME = "input.png"  # the run mode saves the preprocessed front image here


def glb_path(cfg) -> Path:
    folder = sample_folder(cfg)
    if folder is None:
        raise InputError("backbone=unique3d needs backbone.outputs=DIR and backbone.sample=NAME (a folder holding "
                         "the GLB Unique3D wrote), or backbone.run=true")
    if not folder.is_dir():
        raise InputError(f"{folder}: folder not found (backbone.outputs/backbone.sample)")
    glbs = sorted(folder.glob("*.glb"))
    if len(glbs) != 1:
        raise InputError(f"{folder}: holds {len(glbs)} .glb files; put the one GLB Unique3D wrote "
                         f"(generated_<time>.glb) in each sample folder")
    return glbs[0]


def import_sample(cfg, device=None) -> State:
    """The state of one Unique3D sample: the GLB (Y up, front +Z, its own scale) with its
    linear vertex colours turned to sRGB, the views file when present, the input picture."""
    path = glb_path(cfg)
    mesh = load_mesh(path)
    if mesh.vertex_colors is None:
        raise InputError(f"{path}: has no vertex colours (Unique3D writes linear-RGB vertex colours)")
    mesh = to_project_frame(mesh.with_(vertex_colors=linear_to_srgb(mesh.vertex_colors)), UNIQUE3D.mesh_matrix())
    folder = sample_folder(cfg)
    use = cfg.views if cfg.views is not None else has_views(folder)
    views = read_views(folder, TOOL) if use else None
    source = cfg.input or (folder / INPUT_NAME if (folder / INPUT_NAME).is_file() else None)
    if source is None:
        raise InputError(f"backbone=unique3d needs input=IMAGE (the RGBA picture the sample was made from), or "
                         f"{folder / INPUT_NAME} as the run mode saves it")
    image = load_input_image(source, res=cfg.input_res, foreground_ratio=UNIQUE3D.foreground_ratio,
                             background_removal=cfg.input_background_removal,
                             background_model=cfg.input_background_model)
    state = State(input_image=image, mesh=mesh, convention=UNIQUE3D.name, views=views, backbone_frame=np.eye(4))
    return state if device is None else state.to(device)


def unique3d_backbone(cfg, ctx: StageContext) -> RunResult:
    """Import one sample (``backbone.run=true`` generates it first with Unique3D's code)."""
    cfg = cfg if isinstance(cfg, Unique3DConfig) else validate(cfg, Unique3DConfig, "backbone")
    if cfg.run:
        from .runner import generate
        generate(cfg, ctx)
    return RunResult(state=import_sample(cfg, ctx.device))
