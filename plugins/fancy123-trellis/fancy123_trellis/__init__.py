"""Fancy123 backbone plugin for TRELLIS (microsoft/TRELLIS), image-to-3D.

Import mode reads the GLB TRELLIS's ``example.py`` writes (``sample.glb``), one per sample:
``<outputs>/<sample>/sample.glb`` (the layout its run mode writes) or ``<outputs>/<sample>.glb``::

    fancy123 backbone=trellis backbone.outputs=trellis_out backbone.sample=lion input=lion.png
    fancy123 backbone=trellis backbone.run=true backbone.outputs=out backbone.package_path=~/TRELLIS input=photo.png

TRELLIS's output is not posed like the input, so camera search runs in full mode (azimuth,
elevation and FOV). Settings: :class:`TrellisConfig`; the convention: :mod:`fancy123_trellis.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import TRELLIS

VIEWS_FILE = "fancy123_views.png"


@dataclass
class TrellisConfig(InputPictureSettings):
    """TRELLIS's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "folder of TRELLIS outputs: <sample>/sample.glb or <sample>.glb; run mode "
                                      "writes <sample>/ there")
    sample: str = param("0", "the sample's name (its folder, or its GLB's stem) inside outputs")
    views: bool | None = param(None, "use the views file fancy123_views.png/.json in the sample folder: "
                                     "null = when present, true = required, false = never")
    run: bool = param(False, "generate the sample first by calling TRELLIS's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned TRELLIS repository (holds trellis/); "
                                           "null = importable")
    weights: str | None = param(None, "folder of microsoft/TRELLIS-image-large (pipeline.json, ckpts/); "
                                      "null = the Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights (also DINOv2 via torch.hub)")
    simplify: float = param(0.95, "run mode: fraction of faces to_glb removes (example.py)", ge=0, lt=1)
    texture_size: int = param(1024, "run mode: to_glb texture size (example.py)", ge=64)
    view_res: int = param(512, "run mode: side of each saved Gaussian render", ge=16)
    seed: int = param(1, "run mode: pipeline.run seed", ge=0, follows="${seed}")
    convention: str = param("trellis", "the convention of TRELLIS's files (fixed)", choices=["trellis"])
    input: str | None = param(None, "the input picture (RGBA); null = the sample folder's input.png (run mode "
                                    "saves it)", follows="${input}")


def provides(cfg) -> set[str]:
    """MV images when <outputs>/<sample>/fancy123_views.png + .json is there (run=true writes it) or views=true."""
    if cfg.views is False:
        return set()
    if cfg.views or cfg.run:
        return {"views"}
    return {"views"} if cfg.outputs and (Path(cfg.outputs) / cfg.sample / VIEWS_FILE).is_file() else set()


def trellis(cfg, ctx):
    from .importer import trellis_backbone
    return trellis_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("trellis", trellis, "TRELLIS outputs (sample.glb, UV texture, Y up, not posed like the input), "
             "imported or generated", config=TrellisConfig, provides=provides)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(TRELLIS)
