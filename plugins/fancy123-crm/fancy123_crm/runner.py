"""Run mode: CRM's own code generates a sample, written as its ``run.py`` writes it.

CRM is not a pip package: clone it, install its requirements, and set ``backbone.package_path``
to the clone. Weights: ``CRM.pth``, ``pixel-diffusion.pth`` and ``ccm-diffusion.pth`` from the hub
repo ``Zhengyi/CRM`` (``backbone.weights=DIR`` or the Hugging Face cache). Nothing is downloaded
unless ``backbone.allow_download=true``. Steps follow thu-ml/CRM@4964e36:run.py.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from fancy123.backbones.upstream import find_weights, hub_access, import_upstream
from fancy123.components import StageContext
from fancy123.io.images import load_input_image
from fancy123.state import InputError

from .convention import FILES

TOOL = "CRM"
INSTALL = "git clone https://github.com/thu-ml/CRM and install its requirements.txt (it is not a pip package)"
WEIGHTS_REPO = "Zhengyi/CRM"
WEIGHT_FILES = ["CRM.pth", "pixel-diffusion.pth", "ccm-diffusion.pth"]


def generate(cfg, ctx: StageContext) -> Path:
    """Write the sample's files (run.py's names) into ``outputs[/sample]``; InputError (one
    line) for missing code, weights, input or CUDA."""
    if not cfg.outputs:
        raise InputError("backbone.run=true needs backbone.outputs=DIR (where CRM's files go)")
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture to generate from)")
    with hub_access(cfg.allow_download):
        pipelines = import_upstream("pipelines", cfg.package_path, TOOL, INSTALL)
        crm_model = import_upstream("model", cfg.package_path, TOOL, INSTALL)
        inference = import_upstream("inference", cfg.package_path, TOOL, INSTALL)
        repo = Path(cfg.package_path or Path(pipelines.__file__).parent)
        weights = find_weights(cfg.weights, WEIGHTS_REPO, WEIGHT_FILES, TOOL, cfg.allow_download)
        if ctx.device.type != "cuda":
            raise InputError("CRM run mode needs a CUDA device (device=cuda): its mesh export uses nvdiffrast's "
                             "CUDA rasteriser")
        return _generate(cfg, repo, weights, pipelines, crm_model, inference)


def _file(weights: str, name: str) -> str:
    if os.path.isdir(weights):
        return os.path.join(weights, name)
    from huggingface_hub import hf_hub_download  # only with allow_download=true
    return hf_hub_download(repo_id=weights, filename=name)


def _generate(cfg, repo: Path, weights: str, pipelines, crm_model, inference) -> Path:
    import torch
    from omegaconf import OmegaConf
    from PIL import Image

    out = Path(cfg.outputs) / cfg.sample if cfg.sample else Path(cfg.outputs)
    out.mkdir(parents=True, exist_ok=True)
    # run.py's preprocessing: the cut-out at its own size, padded square, on grey 127, RGB
    rgba = load_input_image(cfg.input, res=256, foreground_ratio=1.0, recentre=False,
                            background_removal=cfg.input_background_removal, background_model=cfg.input_background_model)
    pil = Image.fromarray((rgba.numpy() * 255 + 0.5).astype(np.uint8), "RGBA")
    side = max(pil.size)
    square = Image.new("RGBA", (side, side), (127, 127, 127, 255))
    square.alpha_composite(pil, ((side - pil.width) // 2, (side - pil.height) // 2))
    img = square.convert("RGB")
    img.save(out / FILES["input"])

    specs = json.loads((repo / "configs" / "specs_objaverse_total.json").read_text())
    model = crm_model.CRM(specs).to("cuda")
    model.load_state_dict(torch.load(_file(weights, "CRM.pth"), map_location="cuda"), strict=False)
    stage1 = OmegaConf.load(repo / "configs" / "nf7_v3_SNR_rd_size_stroke.yaml").config
    stage2 = OmegaConf.load(repo / "configs" / "stage2-v2-snr.yaml").config
    stage1.models.resume = _file(weights, "pixel-diffusion.pth")
    stage2.models.resume = _file(weights, "ccm-diffusion.pth")
    cwd = os.getcwd()
    os.chdir(repo)  # the configs name files relative to the repository
    try:
        pipeline = pipelines.TwoStagePipeline(stage1.models, stage2.models, stage1.sampler, stage2.sampler)
        rt = pipeline(img, scale=cfg.scale, step=cfg.step)
        np_imgs = np.concatenate(rt["stage1_images"], 1)
        np_xyzs = np.concatenate(rt["stage2_images"], 1)
        Image.fromarray(np_imgs).save(out / FILES["views"])
        Image.fromarray(np_xyzs).save(out / FILES["ccm"])
        _, obj_zip = inference.generate3d(model, np_imgs, np_xyzs, "cuda")
    finally:
        os.chdir(cwd)
    shutil.copy(obj_zip, out / FILES["mesh"])
    return out
