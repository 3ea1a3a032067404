"""Run mode: Hunyuan3D-2's own code makes ``<outputs>/<sample>/`` (mesh.glb, texture.glb,
input.png) plus the views file (the paint stage's multiview images).

Calls the upstream API as minimal_demo.py does (Tencent/Hunyuan3D-2 minimal_demo.py @2958129):
``Hunyuan3DDiTFlowMatchingPipeline.from_pretrained(path)``, ``pipeline(image=..., num_inference_steps=,
mc_algo="mc", generator=...)[0]``, ``FloaterRemover``, ``DegenerateFaceRemover``, ``FaceReducer``;
then ``Hunyuan3DPaintPipeline.from_pretrained(path)(mesh, image=...)``. The paint stage keeps its
multiview images in memory; they are read from its ``bake_from_multiview(views, camera_elevs,
camera_azims, view_weights, ...)`` call (hy3dgen/texgen/pipelines.py), with their cameras. Not
exercised in the tests (no weights there): the error paths are.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from fancy123.backbones.upstream import find_weights, hub_access, import_upstream
from fancy123.backbones.views_file import write_views
from fancy123.cameras import Cameras
from fancy123.io.atomic import atomic_write
from fancy123.io.images import load_input_image, save_image, to_tensor
from fancy123.render import render_alpha
from fancy123.state import InputError, Mesh

from .convention import CAMERA_DISTANCE, FOREGROUND_RATIO, ORTHO_EXTENT
from .importer import paint_frame

TOOL = "Hunyuan3D-2"
HUB_REPO = "tencent/Hunyuan3D-2"
# hy3dgen/shapegen/utils.py smart_load_model: <path>/<subfolder>/config.yaml and model.fp16.safetensors
# (use_safetensors=True, variant "fp16", the defaults of Hunyuan3DDiTPipeline.from_pretrained)
SHAPE_FILES = ("hunyuan3d-dit-v2-0/config.yaml", "hunyuan3d-dit-v2-0/model.fp16.safetensors")
PAINT_FILES = ("hunyuan3d-paint-v2-0", "hunyuan3d-delight-v2-0")
INSTALL = ("Hunyuan3D-2's code (git clone https://github.com/Tencent/Hunyuan3D-2; pip install -r requirements.txt "
           "and pip install -e . there; for painting also build hy3dgen/texgen/custom_rasterizer and "
           "differentiable_renderer as its README says)")


def output_root(cfg, ctx) -> Path:
    if cfg.outputs:
        return Path(cfg.outputs)
    if ctx.out_dir is not None:
        return Path(ctx.out_dir) / "hunyuan3d"
    raise InputError("backbone.run=true needs backbone.outputs=DIR (where Hunyuan3D-2's files go) or a run directory")


def hy3dgen_models(files) -> str | None:
    """Hunyuan3D-2's own model folder ($HY3DGEN_MODELS or ~/.cache/hy3dgen, then tencent/Hunyuan3D-2:
    hy3dgen's smart_load_model looks there first) when it holds ``files``."""
    base = Path(os.environ.get("HY3DGEN_MODELS", "~/.cache/hy3dgen")).expanduser() / HUB_REPO
    return str(base) if all((base / f).exists() for f in files) else None


def export(tm, path: Path) -> None:
    with atomic_write(path) as tmp:
        tm.export(tmp, file_type="glb")


def save_paint_views(folder: Path, textured, captured: dict, res: int) -> None:
    """The paint stage's elevation-0 views at ``res``, RGBA with the mesh's silhouette as alpha,
    as the views file (cameras in the paint frame the import mode uses)."""
    keep = [i for i, e in enumerate(captured["elevs"]) if float(e) == 0.0]
    elevs = [0.0] * len(keep)
    azims = [float(captured["azims"][i]) for i in keep]
    rgb = torch.stack([to_tensor(captured["views"][i].convert("RGB").resize((res, res), Image.BICUBIC)) for i in keep])
    mesh = Mesh(torch.as_tensor(np.asarray(textured.vertices), dtype=torch.float32),
                torch.as_tensor(np.asarray(textured.faces), dtype=torch.int64))
    mesh, _ = paint_frame(mesh)
    cams = Cameras.from_orbit(elevs, azims, CAMERA_DISTANCE, res, ortho_extent=ORTHO_EXTENT)
    with torch.no_grad():
        alpha = render_alpha(mesh, cams)
    write_views(folder, torch.cat([rgb, alpha[..., None]], -1), elevs, azims, CAMERA_DISTANCE,
                ortho_extent=ORTHO_EXTENT, background=(1.0, 1.0, 1.0),
                source="hunyuan3d run mode (Hunyuan3DPaintPipeline multiviews, elevation-0 views)")


def generate(cfg, ctx) -> Path:
    """Run Hunyuan3D-2 on ``input``; write ``<outputs>/<sample>/`` and return ``outputs``."""
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture Hunyuan3D-2 reconstructs)")
    root = output_root(cfg, ctx)
    folder = root / cfg.sample
    files = SHAPE_FILES + (PAINT_FILES if cfg.texture else ())
    with hub_access(cfg.allow_download):
        weights = find_weights(cfg.weights or hy3dgen_models(files), HUB_REPO, files, TOOL, cfg.allow_download)
        shapegen = import_upstream("hy3dgen.shapegen", cfg.package_path, TOOL, INSTALL)
        texgen = import_upstream("hy3dgen.texgen", cfg.package_path, TOOL, INSTALL) if cfg.texture else None
        device = str(ctx.device)
        rgba = load_input_image(cfg.input, recentre=False, background_removal=cfg.input_background_removal,
                                background_model=cfg.input_background_model)
        picture = Image.fromarray((rgba.numpy() * 255 + 0.5).astype(np.uint8), mode="RGBA")
        save_image(load_input_image(cfg.input, res=512, foreground_ratio=FOREGROUND_RATIO,
                                    background_removal=cfg.input_background_removal,
                                    background_model=cfg.input_background_model), folder / "input.png")
        pipeline = shapegen.Hunyuan3DDiTFlowMatchingPipeline.from_pretrained(weights, device=device)
        mesh = pipeline(image=picture, num_inference_steps=cfg.steps, mc_algo="mc",
                        generator=torch.manual_seed(cfg.seed))[0]
        mesh = shapegen.FloaterRemover()(mesh)
        mesh = shapegen.DegenerateFaceRemover()(mesh)
        mesh = shapegen.FaceReducer()(mesh, max_facenum=cfg.max_faces)
        export(mesh, folder / "mesh.glb")
        if texgen is not None:
            if Path(weights).is_dir():
                # Hunyuan3DPaintPipeline.from_pretrained only resolves hub ids (a local folder
                # raises FileNotFoundError there); its config takes the two model folders.
                pipelines = import_upstream("hy3dgen.texgen.pipelines", cfg.package_path, TOOL, INSTALL)
                config = pipelines.Hunyuan3DTexGenConfig(str(Path(weights) / "hunyuan3d-delight-v2-0"),
                                                         str(Path(weights) / "hunyuan3d-paint-v2-0"))
                config.device = device
                paint = texgen.Hunyuan3DPaintPipeline(config)
            else:  # allow_download: the hub id, fetched by the upstream loader
                paint = texgen.Hunyuan3DPaintPipeline.from_pretrained(weights)
            captured: dict = {}
            bake = paint.bake_from_multiview

            def capture(views, camera_elevs, camera_azims, view_weights, *args, **kwargs):
                captured.update(views=list(views), elevs=list(camera_elevs), azims=list(camera_azims))
                return bake(views, camera_elevs, camera_azims, view_weights, *args, **kwargs)

            paint.bake_from_multiview = capture
            textured = paint(mesh, image=picture)
            export(textured, folder / "texture.glb")
            if captured:
                save_paint_views(folder, textured, captured, cfg.view_res)
    return root
