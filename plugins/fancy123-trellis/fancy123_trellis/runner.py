"""Run mode: TRELLIS's own code makes ``<outputs>/<sample>/`` (sample.glb, sample.ply, input.png)
plus the views file (renders of its Gaussians).

Calls the upstream API as example.py does (microsoft/TRELLIS example.py @2df2c2d,
trellis/utils/render_utils.py @06feb3a): ``TrellisImageTo3DPipeline.from_pretrained(dir)``,
``pipeline.run(image, seed=...)``, ``postprocessing_utils.to_glb(gaussian, mesh, simplify=...,
texture_size=...)``, ``gaussian.save_ply(...)``, and ``render_utils.render_frames`` at the
cameras of ``yaw_pitch_r_fov_to_extrinsics_intrinsics``. Not exercised in the tests (no
weights there): the error paths are.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from fancy123.backbones.upstream import find_weights, hub_access, import_upstream
from fancy123.backbones.views_file import write_views
from fancy123.io.atomic import atomic_write
from fancy123.io.images import load_input_image, open_image, save_image
from fancy123.state import InputError

from .convention import FOREGROUND_RATIO, TRELLIS, trellis_yaw

HUB_REPO = "microsoft/TRELLIS-image-large"
WEIGHT_FILES = ("pipeline.json",)
INSTALL = ("TRELLIS's code (git clone --recurse-submodules https://github.com/microsoft/TRELLIS; run its "
           "setup.sh for the dependencies it lists)")
# The image conditioner is DINOv2, loaded with torch.hub (trellis/pipelines/trellis_image_to_3d.py).
DINOV2_REPO_DIR = "facebookresearch_dinov2_main"


def output_root(cfg, ctx) -> Path:
    if cfg.outputs:
        return Path(cfg.outputs)
    if ctx.out_dir is not None:
        return Path(ctx.out_dir) / "trellis"
    raise InputError("backbone.run=true needs backbone.outputs=DIR (where TRELLIS's files go) or a run directory")


def check_dinov2(allow_download: bool) -> None:
    """TRELLIS loads DINOv2 through torch.hub, which downloads it when it is not cached."""
    hub = Path(torch.hub.get_dir())
    if not allow_download and not (hub / DINOV2_REPO_DIR).is_dir():
        raise InputError(f"TRELLIS needs DINOv2 in the torch.hub cache ({hub / DINOV2_REPO_DIR}, e.g. run "
                         f"torch.hub.load('facebookresearch/dinov2', 'dinov2_vitl14_reg') once); or set "
                         f"backbone.allow_download=true")


def generate(cfg, ctx) -> Path:
    """Run TRELLIS on ``input``; write ``<outputs>/<sample>/`` and return ``outputs``."""
    if not cfg.input:
        raise InputError("backbone.run=true needs input=IMAGE (the picture TRELLIS reconstructs)")
    root = output_root(cfg, ctx)
    folder = root / cfg.sample
    with hub_access(cfg.allow_download):
        weights = find_weights(cfg.weights, HUB_REPO, WEIGHT_FILES, "TRELLIS", cfg.allow_download)
        pipelines = import_upstream("trellis.pipelines", cfg.package_path, "TRELLIS", INSTALL)
        render_utils = import_upstream("trellis.utils.render_utils", cfg.package_path, "TRELLIS", INSTALL)
        post = import_upstream("trellis.utils.postprocessing_utils", cfg.package_path, "TRELLIS", INSTALL)
        check_dinov2(cfg.allow_download)
        pipeline = pipelines.TrellisImageTo3DPipeline.from_pretrained(weights)
        pipeline.to(ctx.device)
        picture = open_image(cfg.input)  # TRELLIS crops and removes the background itself
        # what the import mode reads as the input: the picture recentred as TRELLIS crops it
        save_image(load_input_image(cfg.input, res=518, foreground_ratio=FOREGROUND_RATIO,
                                    background_removal=cfg.input_background_removal,
                                    background_model=cfg.input_background_model), folder / "input.png")
        outputs = pipeline.run(picture, seed=cfg.seed)
        gaussian, mesh = outputs["gaussian"][0], outputs["mesh"][0]
        glb = post.to_glb(gaussian, mesh, simplify=cfg.simplify, texture_size=cfg.texture_size)
        with atomic_write(folder / "sample.glb") as tmp:
            glb.export(tmp, file_type="glb")
        with atomic_write(folder / "sample.ply") as tmp:
            gaussian.save_ply(str(tmp))
        yaws = [trellis_yaw(a) for a in TRELLIS.azimuths]
        pitches = [np.radians(e) for e in TRELLIS.elevations]
        extr, intr = render_utils.yaw_pitch_r_fov_to_extrinsics_intrinsics(yaws, pitches, TRELLIS.distance,
                                                                           TRELLIS.fov_y_deg)
        frames = render_utils.render_frames(gaussian, extr, intr, {"resolution": cfg.view_res, "bg_color": (1, 1, 1)},
                                            verbose=False)["color"]
        tiles = torch.from_numpy(np.stack(frames)).float() / 255.0  # (4, h, w, 3) uint8 -> [0, 1]
        write_views(folder, tiles, TRELLIS.elevations, TRELLIS.azimuths, TRELLIS.distance,
                    fov_y_deg=TRELLIS.fov_y_deg, background=TRELLIS.background,
                    source="trellis run mode (render_utils.render_frames of the Gaussians, yaw 180 - azimuth)")
    return root
