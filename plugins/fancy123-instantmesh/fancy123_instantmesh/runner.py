"""Run mode: InstantMesh's own code generates a sample, written in the stock ``run.py`` layout.

The upstream repository is not a pip package: clone it, install its requirements, and set
``backbone.package_path`` to the clone (its ``src`` package and ``configs/`` are used). Weights:
``diffusion_pytorch_model.bin`` and ``<model_config>.ckpt`` from the hub repo
``TencentARC/InstantMesh`` (``backbone.weights=DIR`` or the Hugging Face cache), and the Zero123++
pipeline ``sudo-ai/zero123plus-v1.2`` from the cache. Nothing is downloaded unless
``backbone.allow_download=true``. Calls follow TencentARC/InstantMesh@3ff94c9:run.py.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from fancy123.backbones.upstream import cached_snapshot, find_weights, hub_access, import_upstream
from fancy123.components import StageContext
from fancy123.io.images import load_input_image
from fancy123.state import InputError

TOOL = "InstantMesh"
INSTALL = ("git clone https://github.com/TencentARC/InstantMesh and install its requirements.txt "
           "(it is not a pip package)")
WEIGHTS_REPO = "TencentARC/InstantMesh"
ZERO123PP_REPO = "sudo-ai/zero123plus-v1.2"


def generate(cfg, ctx: StageContext) -> Path:
    """Write ``images/<sample>.png`` and ``meshes/<sample>.obj`` under ``cfg.outputs`` with the
    upstream code; returns that folder. InputError (one line) for missing code, weights, input
    or CUDA."""
    if not cfg.outputs or not cfg.sample:
        raise InputError("backbone.run=true needs backbone.outputs=DIR (where to write images/ and meshes/) and "
                         "backbone.sample=NAME")
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture to generate from)")
    with hub_access(cfg.allow_download):
        camera_util = import_upstream("src.utils.camera_util", cfg.package_path, TOOL, INSTALL)
        train_util = import_upstream("src.utils.train_util", cfg.package_path, TOOL, INSTALL)
        mesh_util = import_upstream("src.utils.mesh_util", cfg.package_path, TOOL, INSTALL)
        infer_util = import_upstream("src.utils.infer_util", cfg.package_path, TOOL, INSTALL)
        repo = Path(cfg.package_path or Path(camera_util.__file__).parents[2])
        config_file = repo / "configs" / f"{cfg.model_config}.yaml"
        if not config_file.is_file():
            raise InputError(f"{config_file}: not found; backbone.model_config names a config in InstantMesh's configs/")
        ckpt = f"{cfg.model_config.replace('-', '_')}.ckpt"
        weights = Path(find_weights(cfg.weights, WEIGHTS_REPO, ["diffusion_pytorch_model.bin", ckpt], TOOL,
                                    cfg.allow_download))
        zero123 = cached_snapshot(ZERO123PP_REPO, ["model_index.json"])
        if zero123 is None and not cfg.allow_download:
            raise InputError(f"{TOOL} needs the Zero123++ pipeline {ZERO123PP_REPO} in the Hugging Face cache "
                             f"(`huggingface-cli download {ZERO123PP_REPO}`), or backbone.allow_download=true")
        if ctx.device.type != "cuda":
            raise InputError("InstantMesh run mode needs a CUDA device (device=cuda): its FlexiCubes "
                             "mesh extraction uses nvdiffrast")
        return _generate(cfg, ctx.device, repo, config_file, weights, zero123, camera_util, train_util,
                         mesh_util, infer_util)


def _weight_file(weights: Path, name: str) -> str:
    """A file inside a weights folder, or the hub id when downloads are allowed."""
    return str(weights / name) if weights.is_dir() else _download(str(weights), name)


def _download(repo_id: str, name: str) -> str:
    from huggingface_hub import hf_hub_download  # only reached with allow_download=true
    return hf_hub_download(repo_id=repo_id, filename=name, repo_type="model")


def _generate(cfg, device, repo, config_file, weights, zero123, camera_util, train_util, mesh_util, infer_util) -> Path:
    from diffusers import DiffusionPipeline, EulerAncestralDiscreteScheduler
    from einops import rearrange
    from omegaconf import OmegaConf
    from PIL import Image
    from torchvision.transforms import v2

    torch.manual_seed(cfg.seed)
    config = OmegaConf.load(config_file)
    infer_config = config.infer_config
    pipeline = DiffusionPipeline.from_pretrained(str(zero123) if zero123 else ZERO123PP_REPO,
                                                 custom_pipeline=str(repo / "zero123plus"), torch_dtype=torch.float16)
    pipeline.scheduler = EulerAncestralDiscreteScheduler.from_config(pipeline.scheduler.config,
                                                                     timestep_spacing="trailing")
    unet = torch.load(_weight_file(weights, "diffusion_pytorch_model.bin"), map_location="cpu")
    pipeline.unet.load_state_dict(unet, strict=True)
    pipeline = pipeline.to(device)
    model = train_util.instantiate_from_config(config.model_config)
    ckpt = f"{cfg.model_config.replace('-', '_')}.ckpt"
    state = torch.load(_weight_file(weights, ckpt), map_location="cpu")["state_dict"]
    model.load_state_dict({k[14:]: v for k, v in state.items() if k.startswith("lrm_generator.")}, strict=True)
    model = model.to(device)
    model.init_flexicubes_geometry(device, fovy=30.0)
    model = model.eval()

    # input as run.py prepares it: RGBA, foreground resized to 0.85 of the side
    rgba = load_input_image(cfg.input, res=512, foreground_ratio=1.0, background_removal=cfg.input_background_removal,
                            background_model=cfg.input_background_model)
    pil = Image.fromarray((rgba.numpy() * 255 + 0.5).astype(np.uint8), "RGBA")
    pil = infer_util.resize_foreground(pil, 0.85)
    mv = pipeline(pil, num_inference_steps=cfg.diffusion_steps).images[0]
    out = Path(cfg.outputs)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "meshes").mkdir(parents=True, exist_ok=True)
    mv.save(out / "images" / f"{cfg.sample}.png")
    images = torch.from_numpy(np.asarray(mv, dtype=np.float32) / 255.0).permute(2, 0, 1).contiguous()
    images = rearrange(images, "c (n h) (m w) -> (n m) c h w", n=3, m=2)[None].to(device)
    images = v2.functional.resize(images, 320, interpolation=3, antialias=True).clamp(0, 1)
    cams = camera_util.get_zero123plus_input_cameras(batch_size=1, radius=4.0).to(device)
    with torch.no_grad():
        planes = model.forward_planes(images, cams)
        vertices, faces, colors = model.extract_mesh(planes, use_texture_map=False, **infer_config)
    mesh_util.save_obj(vertices, faces, colors, str(out / "meshes" / f"{cfg.sample}.obj"))
    return out
