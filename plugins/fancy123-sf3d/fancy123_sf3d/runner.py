"""Run mode: SF3D's own code makes the sample folder, in run.py's layout.

Calls the upstream API as run.py does (Stability-AI/stable-fast-3d run.py @070ece1,
sf3d/system.py @00c3dab): ``SF3D.from_pretrained(dir, config_name="config.yaml",
weight_name="model.safetensors")``, ``model.run_image(rgba, bake_resolution=..., remesh=...)``
-> a textured trimesh, exported as ``mesh.glb``. SF3D renders no views, so none are saved.
Not exercised in the tests (no weights there): the error paths are.
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from fancy123.backbones.upstream import find_weights, hub_access, import_upstream
from fancy123.io.atomic import atomic_write
from fancy123.io.images import load_input_image
from fancy123.state import InputError

from .convention import FOREGROUND_RATIO

HUB_REPO = "stabilityai/stable-fast-3d"  # gated: accept its licence on the hub page first
WEIGHT_FILES = ("config.yaml", "model.safetensors")
INSTALL = ("SF3D's code (git clone https://github.com/Stability-AI/stable-fast-3d; pip install -r "
           "requirements.txt there, which builds its texture_baker and uv_unwrapper)")
COND_RES = 512  # cond_image_size of the hub config; prepare_image resizes to it anyway


def output_root(cfg, ctx) -> Path:
    if cfg.outputs:
        return Path(cfg.outputs)
    if ctx.out_dir is not None:
        return Path(ctx.out_dir) / "sf3d"
    raise InputError("backbone.run=true needs backbone.outputs=DIR (where SF3D's files go) or a run directory")


def generate(cfg, ctx) -> Path:
    """Run SF3D on ``input``; write ``<outputs>/<sample>/input.png`` and ``mesh.glb`` as run.py
    does. Returns the outputs folder."""
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture SF3D reconstructs)")
    root = output_root(cfg, ctx)
    folder = root / cfg.sample
    with hub_access(cfg.allow_download):
        weights = find_weights(cfg.weights, HUB_REPO, WEIGHT_FILES, "SF3D", cfg.allow_download)
        system = import_upstream("sf3d.system", cfg.package_path, "SF3D", INSTALL)
        device = str(ctx.device)
        model = system.SF3D.from_pretrained(weights, config_name="config.yaml", weight_name="model.safetensors")
        model.to(device)
        model.eval()
        # run.py: rembg, resize_foreground(0.85), kept RGBA and saved as input.png
        rgba = load_input_image(cfg.input, res=COND_RES, foreground_ratio=FOREGROUND_RATIO,
                                background_removal=cfg.input_background_removal,
                                background_model=cfg.input_background_model)
        image = Image.fromarray((rgba.numpy() * 255 + 0.5).astype(np.uint8), mode="RGBA")
        with atomic_write(folder / "input.png") as tmp:
            image.save(tmp, format="PNG")
        autocast = (torch.autocast(device_type="cuda", dtype=torch.float16) if device.startswith("cuda")
                    else contextlib.nullcontext())
        with torch.no_grad(), autocast:
            mesh, _ = model.run_image(image, bake_resolution=cfg.texture_resolution, remesh=cfg.remesh)
        with atomic_write(folder / "mesh.glb") as tmp:
            mesh.export(tmp, file_type="glb", include_normals=True)
    return root
