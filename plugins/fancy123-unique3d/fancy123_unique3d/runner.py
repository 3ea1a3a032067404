"""Run mode: Unique3D's own code generates a sample as its Gradio app's ``generate3dv2`` does
(AiuniAI/Unique3D@a4f4ad2:app/gradio_3dgen.py), and also saves what the app keeps in memory:
the 4 RGB views as the views file and the preprocessed front image as ``input.png``.

Unique3D is not a pip package: clone it, install its requirements (pytorch3d, ...), and set
``backbone.package_path`` to the clone. Weights: the ``ckpt/`` folder of the hub Space
``Wuvin/Unique3D`` (controlnet-tile/, image2normal/, img2mvimg/, realesrgan-x4.onnx,
v1-inference.yaml) in ``<package_path>/ckpt`` or ``backbone.weights=DIR``; the app loads them by
relative paths, so it runs with the clone as the working folder. The SD 1.5 base models it names
must be in the Hugging Face cache; nothing is downloaded unless ``backbone.allow_download=true``.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from fancy123.backbones.upstream import hub_access, import_upstream
from fancy123.backbones.views_file import write_views
from fancy123.components import StageContext
from fancy123.io.images import load_input_image
from fancy123.state import InputError

from . import sample_folder
from .convention import EXPORT_SCALE, UNIQUE3D

TOOL = "Unique3D"
INSTALL = "git clone https://github.com/AiuniAI/Unique3D and install its requirements (it is not a pip package)"
CKPT = ["controlnet-tile", "image2normal", "img2mvimg", "realesrgan-x4.onnx", "v1-inference.yaml"]
CKPT_URL = "https://huggingface.co/spaces/Wuvin/Unique3D/tree/main/ckpt"


def find_ckpt(cfg, repo: Path) -> Path:
    """The folder holding Unique3D's ckpt/ contents; InputError naming them and where they go."""
    folder = Path(cfg.weights).expanduser() if cfg.weights else repo / "ckpt"
    missing = [name for name in CKPT if not (folder / name).exists()]
    if missing:
        where = f"backbone.weights={cfg.weights}" if cfg.weights else f"{folder}"
        raise InputError(f"Unique3D weights not found: {where} lacks {', '.join(missing)}; extract the ckpt/ folder "
                         f"of {CKPT_URL} to {repo / 'ckpt'} (or a folder given as backbone.weights=DIR)")
    return folder


def generate(cfg, ctx: StageContext) -> Path:
    """Write ``<outputs>/<sample>/generated.glb``, the views file and ``input.png``; InputError
    (one line) for missing code, weights, input or CUDA."""
    if not cfg.outputs or not cfg.sample:
        raise InputError("backbone.run=true needs backbone.outputs=DIR and backbone.sample=NAME (where to write)")
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture to generate from)")
    if not cfg.package_path:
        raise InputError(f"Unique3D run mode needs the upstream code: {INSTALL}, then set "
                         f"backbone.package_path=<its folder> (its app loads ckpt/ by relative paths)")
    repo = Path(cfg.package_path).expanduser()
    with hub_access(cfg.allow_download):
        import_upstream("scripts.utils", cfg.package_path, TOOL, INSTALL)
        ckpt = find_ckpt(cfg, repo)
        if ctx.device.type != "cuda":
            raise InputError("Unique3D run mode needs a CUDA device (device=cuda): its models are loaded on cuda")
        cwd = os.getcwd()
        os.chdir(repo)
        try:
            if ckpt.resolve() != (repo / "ckpt").resolve():
                raise InputError(f"Unique3D loads ckpt/ relative to its clone: link or copy {ckpt} to {repo / 'ckpt'}")
            return _generate(cfg)
        finally:
            os.chdir(cwd)


def _generate(cfg) -> Path:
    from PIL import Image
    from pytorch3d.structures import Meshes

    mvimg = import_upstream("app.custom_models.mvimg_prediction", cfg.package_path, TOOL, INSTALL)
    sr = import_upstream("scripts.refine_lr_to_sr", cfg.package_path, TOOL, INSTALL)
    mvinf = import_upstream("scripts.multiview_inference", cfg.package_path, TOOL, INSTALL)
    utils = import_upstream("scripts.utils", cfg.package_path, TOOL, INSTALL)

    rgba = load_input_image(cfg.input, res=1024, foreground_ratio=1.0, background_removal=cfg.input_background_removal,
                            background_model=cfg.input_background_model)
    preview = Image.fromarray((rgba.numpy() * 255 + 0.5).astype(np.uint8), "RGBA")
    if preview.size[0] <= 512:
        preview = sr.run_sr_fast([preview])[0]
    rgb_pils, front_pil = mvimg.run_mvprediction(preview, remove_bg=False, seed=int(cfg.seed))
    meshes = mvinf.geo_reconstruct(rgb_pils, None, front_pil, do_refine=True, predict_normal=True,
                                   expansion_weight=0.1, init_type="std")
    vertices = meshes.verts_packed() / 2 * 1.35
    vertices[..., [0, 2]] = -vertices[..., [0, 2]]  # as generate3dv2; the GLB writer negates them back
    meshes = Meshes(verts=[vertices], faces=meshes.faces_list(), textures=meshes.textures)
    out = sample_folder(cfg)
    out.mkdir(parents=True, exist_ok=True)
    utils.save_py3dmesh_with_trimesh_fast(meshes, str(out / "generated.glb"))
    tiles = torch.stack([torch.from_numpy(np.asarray(p.convert("RGB").resize((UNIQUE3D.view_res,) * 2),
                                                     dtype=np.float32) / 255) for p in rgb_pils])
    write_views(out, tiles, UNIQUE3D.elevations, UNIQUE3D.azimuths, UNIQUE3D.distance,
                ortho_extent=EXPORT_SCALE, background=UNIQUE3D.background, source="unique3d run mode (MV prediction)")
    front_pil.save(out / "input.png")
    return out
