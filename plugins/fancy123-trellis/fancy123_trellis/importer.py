"""Import mode: a TRELLIS sample as the first state.

Reads ``<outputs>/<sample>/sample.glb`` (or ``<outputs>/<sample>.glb``), the UV-textured GLB of
``postprocessing_utils.to_glb``, already Y up; the views file when present; the input picture
(``input=``, else the sample folder's ``input.png``).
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

from . import TrellisConfig
from .convention import TRELLIS

TOOL = "TRELLIS"
GLB_NAME = "sample.glb"  # example.py: glb.export("sample.glb")


def sample_glb(outputs: Path, sample: str) -> Path:
    """The sample's GLB: <outputs>/<sample>/sample.glb, else <outputs>/<sample>.glb."""
    for path in (outputs / sample / GLB_NAME, outputs / f"{sample}.glb"):
        if path.is_file():
            return path
    raise InputError(f"{outputs}: neither {sample}/{GLB_NAME} nor {sample}.glb; put each TRELLIS sample's GLB "
                     f"(example.py's sample.glb) there, one per sample name")


def trellis_backbone(cfg: TrellisConfig | Mapping, ctx: StageContext) -> RunResult:
    """The sample's mesh (the project frame is the GLB's), its views when the views file is
    there, and the input image. ``cfg``: the settings (a mapping is checked and completed)."""
    cfg = cfg if isinstance(cfg, TrellisConfig) else validate(cfg, TrellisConfig, "backbone")
    if cfg.run:
        from .runner import generate
        outputs = generate(cfg, ctx)
    elif not cfg.outputs:
        raise InputError("backbone=trellis needs backbone.outputs=DIR (holding <sample>/sample.glb or <sample>.glb) "
                         "or backbone.run=true")
    else:
        outputs = Path(cfg.outputs)
    glb = sample_glb(outputs, cfg.sample)
    folder = outputs / cfg.sample
    conv = TRELLIS
    mesh = to_project_frame(load_mesh(glb), conv.mesh_matrix())
    if mesh.vertex_colors is None and mesh.texture is None:
        mesh = mesh.with_(vertex_colors=torch.full_like(mesh.vertices, 0.7))
    backbone_frame = np.eye(4)
    backbone_frame[:3, :3] = np.linalg.inv(conv.mesh_matrix())
    use_views = cfg.views if cfg.views is not None else has_views(folder)
    views = read_views(folder, TOOL) if use_views else None
    picture = cfg.input or (folder / "input.png")
    if not cfg.input and not Path(picture).is_file():
        raise InputError(f"backbone=trellis needs input=IMAGE (the RGBA picture TRELLIS was given; it saves none) "
                         f"or {picture}")
    image = load_input_image(picture, res=cfg.input_res, foreground_ratio=conv.foreground_ratio,
                             background_removal=cfg.input_background_removal,
                             background_model=cfg.input_background_model)
    state = State(input_image=image, mesh=mesh, convention=conv.name, views=views, backbone_frame=backbone_frame)
    return RunResult(state=state.to(ctx.device))
