"""Fancy123 backbone plugin for TripoSR (VAST-AI-Research/TripoSR).

Import mode reads what TripoSR's ``run.py`` writes (``<outputs>/<sample>/mesh.obj`` or
``mesh.glb``, ``input.png``), plus the views file its run mode saves::

    fancy123 backbone=triposr backbone.outputs=output/ backbone.sample=0 input=photo.png
    fancy123 backbone=triposr backbone.run=true backbone.outputs=out/ backbone.package_path=~/TripoSR input=photo.png

Settings: :class:`TripoSRConfig`; the convention: :mod:`fancy123_triposr.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import TRIPOSR

VIEWS_FILE = "fancy123_views.png"


@dataclass
class TripoSRConfig(InputPictureSettings):
    """TripoSR's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "the folder TripoSR wrote (its --output-dir); run mode writes there too")
    sample: str = param("0", "the sample's folder inside outputs (run.py numbers its inputs 0, 1, ...)")
    mesh_format: str = param("auto", "which mesh file to read: auto (mesh.obj, else mesh.glb), obj or glb",
                             choices=["auto", "obj", "glb"])
    views: bool | None = param(None, "use the views file fancy123_views.png/.json in the sample folder: "
                                     "null = when present, true = required, false = never")
    run: bool = param(False, "generate the sample first by calling TripoSR's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned TripoSR repository (holds tsr/); null = importable")
    weights: str | None = param(None, "folder holding config.yaml and model.ckpt (stabilityai/TripoSR); "
                                      "null = the Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    mc_resolution: int = param(256, "run mode: marching-cubes grid resolution (run.py --mc-resolution)", ge=32)
    chunk_size: int = param(8192, "run mode: evaluation chunk size (run.py --chunk-size; 0 = no chunking)", ge=0)
    view_res: int = param(256, "run mode: side of each saved view (TSR.render height/width)", ge=16)
    convention: str = param("triposr", "the convention of TripoSR's files (fixed)", choices=["triposr"])
    input: str | None = param(None, "the input picture (RGBA); null = the sample's input.png (alpha from its grey "
                                    "background)", follows="${input}")


def provides(cfg) -> set[str]:
    """MV images when <outputs>/<sample>/fancy123_views.png + .json is there (run=true writes it) or views=true."""
    if cfg.views is False:
        return set()
    if cfg.views or cfg.run:
        return {"views"}
    return {"views"} if cfg.outputs and (Path(cfg.outputs) / cfg.sample / VIEWS_FILE).is_file() else set()


def triposr(cfg, ctx):
    from .importer import triposr_backbone
    return triposr_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("triposr", triposr, "TripoSR outputs (mesh.obj/glb with vertex colours, Z up), imported or generated",
             config=TripoSRConfig, provides=provides)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(TRIPOSR)
