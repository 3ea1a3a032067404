"""Import mode: InstantMesh's files, in the stock ``run.py`` layout or the Fancy123 pipeline's.

Both lay out ``<outputs>/images/<sample>.png`` (the MV grid) and ``<outputs>/meshes/<sample>.obj``
(``outputs`` is ``<output_path>/<config name>``, e.g. ``outputs/instant-mesh-large``). The paper
pipeline adds ``images/<sample>_normal.png`` (MV normal grid), ``_rmbg`` RGBA copies and
``<sample>_input.png``; that is how ``layout=auto`` tells the two apart (their OBJ frames differ).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from fancy123.backbones.mesh import to_project_frame, world_normals
from fancy123.components import RunResult, StageContext
from fancy123.config import validate
from fancy123.conventions import INSTANTMESH
from fancy123.io.images import load_input_image, load_mv_views, load_normal_maps
from fancy123.io.mesh import load_mesh
from fancy123.state import InputError, State, Views

from .convention import (INSTANTMESH_FANCY123, NORMAL_SUFFIX, STOCK_OBJ_TO_PROJECT, TEXMAP_OBJ_TO_PROJECT,
                         IDENTITY)

log = logging.getLogger(__name__)


def sample_files(outputs: str | Path, sample: str) -> dict[str, Path]:
    """Where each file of ``sample`` lies in an InstantMesh output folder (they may not exist)."""
    images, meshes = Path(outputs) / "images", Path(outputs) / "meshes"
    return {"mv": images / f"{sample}.png", "mv_rgba": images / f"{sample}_rmbg.png",
            "normal": images / f"{sample}{NORMAL_SUFFIX}.png", "normal_rgba": images / f"{sample}{NORMAL_SUFFIX}_rmbg.png",
            "input": images / f"{sample}_input.png", "pipeline_input": images / f"{sample}_pipeline_input.png",
            "mesh": meshes / f"{sample}.obj"}


def resolve_layout(cfg) -> str:
    """``stock`` or ``fancy123``: the configured one, or for ``auto`` the paper pipeline's when
    its extra files (``<sample>_normal.png``, ``_input.png``, ``_pipeline_input.png``) are there."""
    if cfg.layout != "auto":
        return cfg.layout
    if not cfg.outputs:
        return "stock"
    f = sample_files(cfg.outputs, cfg.sample)
    return "fancy123" if any(f[k].is_file() for k in ("normal", "input", "pipeline_input")) else "stock"


def _check_folder(cfg) -> dict[str, Path]:
    if not cfg.outputs or not cfg.sample:
        raise InputError("backbone=instantmesh needs backbone.outputs=DIR (the folder holding images/ and meshes/, "
                         "i.e. run.py's <output_path>/<config name>) and backbone.sample=NAME, or backbone.run=true")
    folder = Path(cfg.outputs)
    if not folder.is_dir():
        raise InputError(f"backbone.outputs={cfg.outputs}: folder not found")
    files = sample_files(folder, cfg.sample)
    if not files["mesh"].is_file():
        inner = sorted(p.name for p in folder.iterdir() if (p / "meshes").is_dir())
        hint = f" (did you mean backbone.outputs={folder / inner[0]}?)" if inner else ""
        raise InputError(f"{files['mesh']}: not found; InstantMesh writes meshes/<sample>.obj under "
                         f"<output_path>/<config name>{hint}")
    if not files["mv"].is_file() and not files["mv_rgba"].is_file():
        raise InputError(f"{files['mv']}: not found; InstantMesh's run.py writes the MV grid images/<sample>.png "
                         f"beside meshes/")
    return files


def _input_image(cfg, files: dict[str, Path], layout: str) -> torch.Tensor:
    if cfg.input:
        path = cfg.input
    elif layout == "fancy123" and files["input"].is_file():
        path = files["input"]  # the paper pipeline's saved input (rembg, foreground ratio 1.0)
    else:
        raise InputError("backbone=instantmesh needs input=IMAGE (the RGBA picture the sample was made from): "
                         "stock run.py saves no processed input")
    return load_input_image(path, res=cfg.input_res, foreground_ratio=INSTANTMESH.foreground_ratio,
                            background_removal=cfg.input_background_removal,
                            background_model=cfg.input_background_model)


def import_sample(cfg, device=None) -> State:
    """The state of one InstantMesh sample (mesh in the project frame, MV views, normals for
    the paper pipeline's layout, the input picture)."""
    files = _check_folder(cfg)
    layout = resolve_layout(cfg)
    conv = INSTANTMESH_FANCY123 if layout == "fancy123" else INSTANTMESH
    mesh = load_mesh(files["mesh"])
    if layout == "fancy123":
        matrix = IDENTITY
    elif mesh.texture is not None:
        matrix = TEXMAP_OBJ_TO_PROJECT  # --export_texmap: save_obj_with_mtl, no vertex flip
    else:
        matrix = STOCK_OBJ_TO_PROJECT  # save_obj: (x, y, -z), winding reversed
    mesh = to_project_frame(mesh, matrix)
    if mesh.vertex_colors is None and mesh.texture is None:
        raise InputError(f"{files['mesh']}: has neither vertex colours nor a texture (InstantMesh writes one of them)")
    backbone_frame = np.eye(4)
    backbone_frame[:3, :3] = np.linalg.inv(np.asarray(matrix, dtype=np.float64))
    grid = files["mv_rgba"] if layout == "fancy123" and files["mv_rgba"].is_file() else files["mv"]
    images = load_mv_views(grid, conv)
    cams = conv.mv_cameras(res=images.shape[1])
    normals = None
    if layout == "fancy123":
        npath = files["normal_rgba"] if files["normal_rgba"].is_file() else files["normal"]
        if npath.is_file():
            # rgb = (n + 1) / 2 in each view's OpenGL camera axes (normal_utils.py
            # postprocess_normal_zero123pp): the core's normal-grid reader, then to the world
            normals = world_normals(load_normal_maps(npath, conv), cams, npath)
        else:
            log.warning("%s: not found; importing without MV normal maps", files["normal"])
    log.info("instantmesh: %s layout, %s", layout, "texture" if mesh.texture is not None else "vertex colours")
    state = State(input_image=_input_image(cfg, files, layout), mesh=mesh, convention=conv.name,
                  views=Views(images, cams, normals), backbone_frame=backbone_frame)
    return state if device is None else state.to(device)


def instantmesh_backbone(cfg, ctx: StageContext) -> RunResult:
    """Import one sample (``backbone.run=true`` generates it first with InstantMesh's code)."""
    from . import InstantMeshConfig
    cfg = cfg if isinstance(cfg, InstantMeshConfig) else validate(cfg, InstantMeshConfig, "backbone")
    if cfg.run:
        from .runner import generate
        generate(cfg, ctx)
    return RunResult(state=import_sample(cfg, ctx.device))
