"""Import mode: TripoSR's sample folder (``<outputs>/<sample>/``) as the first state.

Reads ``mesh.obj`` (or ``mesh.glb``) with vertex colours, or the ``--bake-texture`` OBJ with
``texture.png`` beside it, in TripoSR's Z-up frame; the views file when present; the input
picture (``input=``, else the sample's ``input.png``, RGB on 50% grey).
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
from fancy123.io.images import alpha_from_background, load_input_image, open_image, recenter, to_tensor
from fancy123.io.mesh import load_mesh
from fancy123.state import InputError, State

from . import TripoSRConfig
from .convention import FOREGROUND_RATIO, INPUT_BACKGROUND, TRIPOSR

TOOL = "TripoSR"
MESH_NAMES = {"obj": "mesh.obj", "glb": "mesh.glb"}  # run.py: mesh.{--model-save-format}


def mesh_file(folder: Path, fmt: str) -> Path:
    """The sample's mesh file for ``fmt`` (auto: mesh.obj, else mesh.glb); InputError if absent."""
    names = [MESH_NAMES[fmt]] if fmt != "auto" else list(MESH_NAMES.values())
    for name in names:
        if (folder / name).is_file():
            return folder / name
    raise InputError(f"{folder}: no {' or '.join(names)}; TripoSR's run.py writes <output-dir>/<i>/mesh.obj "
                     f"(or mesh.glb with --model-save-format glb)")


def sample_input(path: Path, res: int) -> torch.Tensor:
    """TripoSR's saved input.png as (res, res, 4) RGBA: RGB on 50% grey (run.py) gets its alpha
    from that background; an RGBA file keeps its own."""
    im = open_image(path)
    if im.mode == "RGBA":
        return load_input_image(path, res=res, foreground_ratio=FOREGROUND_RATIO)
    rgb = to_tensor(im)
    rgba = torch.cat([rgb, alpha_from_background(rgb, INPUT_BACKGROUND)[..., None]], -1)
    if not bool((rgba[..., 3] > 0.5).any()):
        raise InputError(f"{path}: no foreground on TripoSR's 50% grey background; give input=IMAGE (RGBA)")
    return recenter(rgba, FOREGROUND_RATIO, res, str(path))


def triposr_backbone(cfg: TripoSRConfig | Mapping, ctx: StageContext) -> RunResult:
    """The sample's mesh in the project frame, its views (when the views file is there) and the
    input image. ``cfg``: the settings (a mapping is checked and completed with the defaults)."""
    cfg = cfg if isinstance(cfg, TripoSRConfig) else validate(cfg, TripoSRConfig, "backbone")
    if cfg.run:
        from .runner import generate
        outputs = generate(cfg, ctx)
    elif not cfg.outputs:
        raise InputError("backbone=triposr needs backbone.outputs=DIR (the --output-dir TripoSR's run.py wrote) "
                         "or backbone.run=true")
    else:
        outputs = Path(cfg.outputs)
    folder = outputs / cfg.sample
    if not folder.is_dir():
        raise InputError(f"{folder}: no such sample folder; TripoSR's run.py writes <output-dir>/<i>/ for its i-th "
                         f"input (set backbone.sample)")
    conv = TRIPOSR
    mesh = to_project_frame(load_mesh(mesh_file(folder, cfg.mesh_format)), conv.mesh_matrix())
    if mesh.vertex_colors is None and mesh.texture is None:
        mesh = mesh.with_(vertex_colors=torch.full_like(mesh.vertices, 0.7))
    backbone_frame = np.eye(4)
    backbone_frame[:3, :3] = np.linalg.inv(conv.mesh_matrix())  # project -> TripoSR's file frame
    use_views = cfg.views if cfg.views is not None else has_views(folder)
    views = read_views(folder, TOOL) if use_views else None
    if cfg.input:
        image = load_input_image(cfg.input, res=cfg.input_res, foreground_ratio=conv.foreground_ratio,
                                 background_removal=cfg.input_background_removal,
                                 background_model=cfg.input_background_model)
    elif (folder / "input.png").is_file():
        image = sample_input(folder / "input.png", cfg.input_res)
    else:
        raise InputError(f"backbone=triposr needs input=IMAGE (the RGBA picture) or {folder / 'input.png'} "
                         f"(TripoSR's run.py saves it unless --no-remove-bg)")
    state = State(input_image=image, mesh=mesh, convention=conv.name, views=views, backbone_frame=backbone_frame)
    return RunResult(state=state.to(ctx.device))
