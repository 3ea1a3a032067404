"""Import mode: a CRM output folder (``pixel_images.png``, ``output3d.zip``,
``preprocessed_image.png``) as the first state."""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from fancy123.backbones.mesh import to_project_frame
from fancy123.components import RunResult, StageContext
from fancy123.config import validate
from fancy123.io.images import alpha_from_background, load_input_image, load_mv_views, read_image
from fancy123.io.mesh import load_mesh
from fancy123.state import InputError, Mesh, State, Views

from . import CRMConfig
from .convention import CRM, FILES

TOOL = "CRM"


def sample_folder(cfg) -> Path:
    if not cfg.outputs:
        raise InputError("backbone=crm needs backbone.outputs=DIR (CRM's --outdir) [and backbone.sample=NAME], "
                         "or backbone.run=true")
    folder = Path(cfg.outputs) / cfg.sample if cfg.sample else Path(cfg.outputs)
    if not folder.is_dir():
        raise InputError(f"{folder}: folder not found (backbone.outputs/backbone.sample)")
    for key in ("views", "mesh"):
        if not (folder / FILES[key]).is_file():
            raise InputError(f"{folder / FILES[key]}: not found; CRM's run.py writes {FILES['views']}, "
                             f"{FILES['mesh']} and {FILES['input']} into its --outdir")
    return folder


def load_zipped_obj(path: Path) -> Mesh:
    """The OBJ (with its MTL and texture) inside CRM's ``output3d.zip``."""
    try:
        with zipfile.ZipFile(path) as zf, tempfile.TemporaryDirectory() as tmp:
            objs = [n for n in zf.namelist() if n.lower().endswith(".obj")]
            if len(objs) != 1:
                raise InputError(f"{path}: holds {len(objs)} OBJ files; CRM zips exactly one (with its .mtl and .png)")
            for name in zf.namelist():
                if Path(name).is_absolute() or ".." in Path(name).parts:
                    raise InputError(f"{path}: unsafe member name {name!r}")
            zf.extractall(tmp)
            try:
                return load_mesh(Path(tmp) / objs[0])
            except InputError as exc:  # it names the extracted copy, gone when this returns
                raise InputError(str(exc).replace(str(Path(tmp) / objs[0]), f"{path} ({objs[0]})")
                                 .replace(str(Path(tmp)), str(path))) from None
    except zipfile.BadZipFile as exc:
        raise InputError(f"{path}: not a zip archive ({exc})") from None


def _input_image(cfg, folder: Path) -> torch.Tensor:
    if cfg.input:
        return load_input_image(cfg.input, res=cfg.input_res, foreground_ratio=CRM.foreground_ratio,
                                background_removal=cfg.input_background_removal,
                                background_model=cfg.input_background_model)
    path = folder / FILES["input"]
    if not path.is_file():
        raise InputError(f"{path}: not found; give input=IMAGE (the RGBA picture the sample was made from)")
    rgb = read_image(path)[..., :3]  # CRM saves RGB on grey 127, square, not recentred: used as CRM saw it
    rgba = torch.cat([rgb, alpha_from_background(rgb, CRM.background)[..., None]], -1)
    if not bool((rgba[..., 3] > 0.5).any()):
        raise InputError(f"{path}: no foreground on its grey 127 background")
    return F.interpolate(rgba.permute(2, 0, 1)[None], size=(cfg.input_res, cfg.input_res), mode="area")[0].permute(1, 2, 0)


def import_sample(cfg, device=None) -> State:
    """The state of one CRM sample: the zipped OBJ (already Y up, front +Z), the six views, the
    input picture."""
    folder = sample_folder(cfg)
    mesh = to_project_frame(load_zipped_obj(folder / FILES["mesh"]), CRM.mesh_matrix())
    if mesh.texture is None and mesh.vertex_colors is None:
        raise InputError(f"{folder / FILES['mesh']}: its OBJ has no texture (CRM writes a 1024^2 PNG beside it)")
    images = load_mv_views(folder / FILES["views"], CRM)
    views = Views(images, CRM.mv_cameras(res=images.shape[1]))
    state = State(input_image=_input_image(cfg, folder), mesh=mesh, convention=CRM.name, views=views,
                  backbone_frame=np.eye(4))
    return state if device is None else state.to(device)


def crm_backbone(cfg, ctx: StageContext) -> RunResult:
    """Import one sample (``backbone.run=true`` generates it first with CRM's code)."""
    cfg = cfg if isinstance(cfg, CRMConfig) else validate(cfg, CRMConfig, "backbone")
    if cfg.run:
        from .runner import generate
        generate(cfg, ctx)
    return RunResult(state=import_sample(cfg, ctx.device))
