"""Import mode: a Hunyuan3D-2 sample folder as the first state.

Reads the painted GLB (or the bare shape) in Hunyuan3D-2's Y-up frame, normalised as its paint
renderer normalises (bounding-box centre at the origin, bounding radius 0.575) so the paint
cameras apply; the views file when present; the input picture.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from fancy123.backbones.views_file import has_views, read_views
from fancy123.components import RunResult, StageContext
from fancy123.config import validate
from fancy123.io.images import load_input_image
from fancy123.io.mesh import load_mesh
from fancy123.state import InputError, Mesh, State

from . import MESH_NAMES, Hunyuan3DConfig
from .convention import HUNYUAN3D, SCALE_FACTOR

TOOL = "Hunyuan3D-2"


def sample_mesh(folder: Path, name: str | None) -> Path:
    names = [name] if name else list(MESH_NAMES)
    for n in names:
        if (folder / n).is_file():
            return folder / n
    raise InputError(f"{folder}: no {' or '.join(names)}; Hunyuan3D-2's minimal_demo.py writes mesh.glb (shape) "
                     f"and texture.glb (painted), its Gradio app white_mesh.glb and textured_mesh.glb")


def paint_frame(mesh: Mesh) -> tuple[Mesh, np.ndarray]:
    """``mesh`` centred and scaled as mesh_render.py set_mesh does (2 x bounding radius = 1.15),
    and the (4, 4) affine back to the file's coordinates (``State.backbone_frame``)."""
    v = mesh.vertices.double()
    centre = (v.max(0).values + v.min(0).values) / 2
    radius = float((v - centre).norm(dim=-1).max())
    if radius <= 0:
        raise InputError("the Hunyuan3D-2 mesh has no extent (all vertices coincide)")
    scale = SCALE_FACTOR / (2 * radius)
    back = np.eye(4)
    back[:3, :3] /= scale
    back[:3, 3] = centre.numpy()
    return mesh.with_(vertices=((v - centre) * scale).to(mesh.vertices.dtype)), back


def hunyuan3d_backbone(cfg: Hunyuan3DConfig | Mapping, ctx: StageContext) -> RunResult:
    """The sample's mesh (project axes = the file's, paint-frame scale), its views when the
    views file is there, and the input image. ``cfg``: the settings (a mapping is checked)."""
    cfg = cfg if isinstance(cfg, Hunyuan3DConfig) else validate(cfg, Hunyuan3DConfig, "backbone")
    if cfg.run:
        from .runner import generate
        outputs = generate(cfg, ctx)
    elif not cfg.outputs:
        raise InputError("backbone=hunyuan3d needs backbone.outputs=DIR (one folder per sample holding its GLBs) "
                         "or backbone.run=true")
    else:
        outputs = Path(cfg.outputs)
    folder = outputs / cfg.sample
    if not folder.is_dir():
        raise InputError(f"{folder}: no such sample folder (set backbone.sample)")
    conv = HUNYUAN3D
    mesh, backbone_frame = paint_frame(load_mesh(sample_mesh(folder, cfg.mesh_name)))
    if mesh.vertex_colors is None and mesh.texture is None:
        mesh = mesh.with_(vertex_colors=torch.full_like(mesh.vertices, 0.7))
    use_views = cfg.views if cfg.views is not None else has_views(folder)
    views = read_views(folder, TOOL) if use_views else None
    picture = cfg.input or (folder / "input.png")
    if not cfg.input and not Path(picture).is_file():
        raise InputError(f"backbone=hunyuan3d needs input=IMAGE (the RGBA picture Hunyuan3D-2 was given; it saves "
                         f"none) or {picture}")
    image = load_input_image(picture, res=cfg.input_res, foreground_ratio=conv.foreground_ratio,
                             background_removal=cfg.input_background_removal,
                             background_model=cfg.input_background_model)
    state = State(input_image=image, mesh=mesh, convention=conv.name, views=views, backbone_frame=backbone_frame)
    return RunResult(state=state.to(ctx.device))
