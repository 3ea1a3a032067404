"""Fancy123 backbone plugin for SF3D, Stable Fast 3D (Stability-AI/stable-fast-3d).

Import mode reads what SF3D's ``run.py`` writes (``<outputs>/<sample>/mesh.glb``, a PBR GLB,
and ``input.png``)::

    fancy123 backbone=sf3d backbone.outputs=output/ backbone.sample=0 enhancers=[fidelity]
    fancy123 backbone=sf3d backbone.run=true backbone.outputs=out/ \\
        backbone.package_path=~/stable-fast-3d input=photo.png

Settings: :class:`SF3DConfig`; the convention: :mod:`fancy123_sf3d.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import SF3D

VIEWS_FILE = "fancy123_views.png"


@dataclass
class SF3DConfig(InputPictureSettings):
    """SF3D's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "the folder SF3D wrote (its --output-dir); run mode writes there too")
    sample: str = param("0", "the sample's folder inside outputs (run.py numbers its inputs 0, 1, ...)")
    views: bool | None = param(None, "use a views file fancy123_views.png/.json in the sample folder (SF3D "
                                     "renders none; supply one): null = when present, true = required, false = never")
    run: bool = param(False, "generate the sample first by calling SF3D's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned stable-fast-3d repository (holds sf3d/); "
                                           "null = importable")
    weights: str | None = param(None, "folder holding config.yaml and model.safetensors "
                                      "(stabilityai/stable-fast-3d, gated); null = the Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    texture_resolution: int = param(1024, "run mode: texture atlas size (run.py --texture-resolution)", ge=64)
    remesh: str = param("none", "run mode: remeshing (run.py --remesh_option)", choices=["none", "triangle", "quad"])
    convention: str = param("sf3d", "the convention of SF3D's files (fixed)", choices=["sf3d"])
    input: str | None = param(None, "the input picture (RGBA); null = the sample's input.png", follows="${input}")


def provides(cfg) -> set[str]:
    """MV images only from a supplied <outputs>/<sample>/fancy123_views.png + .json or views=true."""
    if cfg.views is False:
        return set()
    if cfg.views:
        return {"views"}
    return {"views"} if cfg.outputs and (Path(cfg.outputs) / cfg.sample / VIEWS_FILE).is_file() else set()


def sf3d(cfg, ctx):
    from .importer import sf3d_backbone
    return sf3d_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("sf3d", sf3d, "SF3D outputs (mesh.glb, PBR albedo + normal map, Y up, input on -Z), imported or generated",
             config=SF3DConfig, provides=provides)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(SF3D)
