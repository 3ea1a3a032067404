"""Run mode: TripoSR's own code makes the sample folder, in run.py's layout, plus the views file.

Calls the upstream API as run.py does (VAST-AI-Research/TripoSR run.py @89067b1, tsr/system.py
@3f54efe): ``TSR.from_pretrained(dir, config_name="config.yaml", weight_name="model.ckpt")``,
``model([image], device)`` -> scene codes, ``model.extract_mesh(...)`` -> trimesh with vertex
colours, and ``model.render(codes, n_views=4, ...)`` -> the NeRF views saved as the views file.
Not exercised in the tests (no weights there): the error paths are.
"""
from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from fancy123.backbones.upstream import find_weights, hub_access, import_upstream
from fancy123.backbones.views_file import write_views
from fancy123.io.atomic import atomic_write
from fancy123.io.images import load_input_image
from fancy123.state import InputError

from .convention import FOREGROUND_RATIO, INPUT_BACKGROUND, TRIPOSR

HUB_REPO = "stabilityai/TripoSR"
WEIGHT_FILES = ("config.yaml", "model.ckpt")
INSTALL = ("TripoSR's code (git clone https://github.com/VAST-AI-Research/TripoSR; pip install -r "
           "requirements.txt there)")
COND_RES = 512  # cond_image_size of the hub config; the model resizes to it anyway


def output_root(cfg, ctx) -> Path:
    if cfg.outputs:
        return Path(cfg.outputs)
    if ctx.out_dir is not None:
        return Path(ctx.out_dir) / "triposr"
    raise InputError("backbone.run=true needs backbone.outputs=DIR (where TripoSR's files go) or a run directory")


def generate(cfg, ctx) -> Path:
    """Run TripoSR on ``input``; write ``<outputs>/<sample>/`` as run.py does (input.png,
    mesh.obj) plus fancy123_views.png/.json. Returns the outputs folder."""
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture TripoSR reconstructs)")
    root = output_root(cfg, ctx)
    folder = root / cfg.sample
    with hub_access(cfg.allow_download):
        weights = find_weights(cfg.weights, HUB_REPO, WEIGHT_FILES, "TripoSR", cfg.allow_download)
        system = import_upstream("tsr.system", cfg.package_path, "TripoSR", INSTALL)
        device = str(ctx.device)
        model = system.TSR.from_pretrained(weights, config_name="config.yaml", weight_name="model.ckpt")
        model.renderer.set_chunk_size(cfg.chunk_size)
        model.to(device)
        # run.py: rembg, resize_foreground(0.85), composite on 50% grey, saved as input.png
        rgba = load_input_image(cfg.input, res=COND_RES, foreground_ratio=FOREGROUND_RATIO,
                                background_removal=cfg.input_background_removal,
                                background_model=cfg.input_background_model)
        grey = torch.tensor(INPUT_BACKGROUND)
        rgb = rgba[..., :3] * rgba[..., 3:] + grey * (1 - rgba[..., 3:])
        image = Image.fromarray((rgb.numpy() * 255 + 0.5).astype(np.uint8))
        with atomic_write(folder / "input.png") as tmp:
            image.save(tmp, format="PNG")
        with torch.no_grad():
            codes = model([image], device=device)
            # extract_mesh(codes, has_vertex_color, resolution=...) in current run.py; older
            # releases take no has_vertex_color.
            params = inspect.signature(model.extract_mesh).parameters
            args = (codes, True) if "has_vertex_color" in params else (codes,)
            mesh = model.extract_mesh(*args, resolution=cfg.mc_resolution)[0]
            renders = model.render(codes, n_views=TRIPOSR.num_views, elevation_deg=0.0,
                                   camera_distance=TRIPOSR.distance, fovy_deg=TRIPOSR.fov_y_deg,
                                   height=cfg.view_res, width=cfg.view_res, return_type="pt")[0]
        with atomic_write(folder / "mesh.obj") as tmp:
            mesh.export(tmp, file_type="obj")
        tiles = torch.stack([r.detach().float().cpu() for r in renders])  # (4, h, w, 3) on white
        write_views(folder, tiles, TRIPOSR.elevations, TRIPOSR.azimuths, TRIPOSR.distance,
                    fov_y_deg=TRIPOSR.fov_y_deg, background=TRIPOSR.background,
                    source="triposr run mode (TSR.render, azimuths linspace(0, 360, 5)[:4])")
    return root
