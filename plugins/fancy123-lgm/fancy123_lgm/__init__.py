"""Fancy123 backbone plugin for LGM (3DTopia/LGM).

LGM's ``infer.py`` saves only 3D Gaussians (``<workspace>/<name>.ply``); the adapter needs the
mesh ``convert.py`` makes from them (``<workspace>/<name>.glb``). Its MV images stay in memory,
so MV views come from the views file the adapter's run mode saves
(``<workspace>/<name>_views/fancy123_views.png`` + ``.json``)::

    fancy123 backbone=lgm backbone.outputs=workspace backbone.sample=cat input=cat.png
    fancy123 backbone=lgm backbone.run=true backbone.package_path=~/LGM backbone.outputs=workspace \\
        input=cat.png device=cuda

Settings: :class:`LGMConfig`; the convention: :mod:`fancy123_lgm.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import LGM

VIEWS_DIR_SUFFIX = "_views"  # <workspace>/<sample>_views/ holds the views file


@dataclass
class LGMConfig(InputPictureSettings):
    """LGM's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "LGM's workspace folder (<name>.ply, convert.py's <name>.glb); run mode "
                                      "writes there too")
    sample: str = param("", "the sample's name (infer.py names files after the input picture)")
    views: bool | None = param(None, "use the views file in <outputs>/<sample>_views/ (written by backbone.run=true): "
                                     "null = when present, true = required, false = never")
    run: bool = param(False, "generate the sample first by calling LGM's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned LGM repository (holds core/, mvdream/, convert.py)")
    weights: str | None = param(None, "folder holding model_fp16_fixrot.safetensors (ashawkey/LGM); "
                                      "null = the Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    model_size: str = param("big", "run mode: LGM's model config (infer.py/convert.py's first argument)",
                            choices=["big", "small", "tiny", "lrm"])
    convention: str = param("lgm", "the convention of LGM's files (fixed)", choices=["lgm"])
    input: str | None = param(None, "the input picture (RGBA) the sample was made from", follows="${input}")


def views_folder(cfg) -> Path | None:
    return Path(cfg.outputs) / f"{cfg.sample}{VIEWS_DIR_SUFFIX}" if cfg.outputs else None


def provides(cfg) -> set[str]:
    """MV images when <outputs>/<sample>_views/ holds the views file (run=true writes it) or views=true.

    None with backbone.views=false."""
    from fancy123.backbones.views_file import has_views
    if cfg.views is False:
        return set()
    if cfg.views or cfg.run:
        return {"views"}
    folder = views_folder(cfg)
    return {"views"} if folder is not None and has_views(folder) else set()


def lgm(cfg, ctx):
    from .importer import lgm_backbone
    return lgm_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("lgm", lgm, "LGM outputs (convert.py's GLB; views from its run mode), imported or generated",
             config=LGMConfig, provides=provides)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(LGM)
