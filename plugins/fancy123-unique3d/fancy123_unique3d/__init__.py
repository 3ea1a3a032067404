"""Fancy123 backbone plugin for Unique3D (AiuniAI/Unique3D).

Unique3D has no CLI: its Gradio app writes one ``generated_<time>.glb`` (vertex colours in
linear RGB). Put it in a sample folder, ``<outputs>/<sample>/`` (any file name, one GLB); the
MV views Unique3D keeps in memory come from the views file its adapter's run mode saves there
(``fancy123_views.png`` + ``.json``). Unique3D already refines its geometry from its own normal
maps, so the ``geometry`` enhancer does not apply::

    fancy123 backbone=unique3d backbone.outputs=out backbone.sample=owl input=owl.png
    fancy123 backbone=unique3d backbone.run=true backbone.package_path=~/Unique3D backbone.outputs=out \\
        backbone.sample=owl input=owl.png device=cuda

Settings: :class:`Unique3DConfig`; the convention: :mod:`fancy123_unique3d.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import UNIQUE3D

REFUSES = {"geometry": "Unique3D already refines its geometry from its own MV normal maps (ISOMER), and saves none"}


@dataclass
class Unique3DConfig(InputPictureSettings):
    """Unique3D's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "the folder of sample folders, each holding one Unique3D GLB; run mode "
                                      "writes there too")
    sample: str = param("", "the sample's folder inside outputs")
    views: bool | None = param(None, "use the views file fancy123_views.png/.json in the sample folder (written by "
                                     "backbone.run=true): null = when present, true = required, false = never")
    run: bool = param(False, "generate the sample first by calling Unique3D's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned Unique3D repository (holds app/, scripts/, ckpt/)")
    weights: str | None = param(None, "folder holding Unique3D's ckpt/ contents (the hub Space Wuvin/Unique3D); "
                                      "null = <package_path>/ckpt")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    seed: int = param(1145, "run mode: sampling seed (run_mvprediction's default)", ge=0)
    convention: str = param("unique3d", "the convention of Unique3D's files (fixed)", choices=["unique3d"])
    input: str | None = param(None, "the input picture (RGBA); null = the sample's input.png (saved by the run mode)",
                              follows="${input}")


def sample_folder(cfg) -> Path | None:
    return (Path(cfg.outputs) / cfg.sample if cfg.sample else Path(cfg.outputs)) if cfg.outputs else None


def provides(cfg) -> set[str]:
    """MV images when <outputs>/<sample>/fancy123_views.png + .json is there (run=true writes it) or views=true."""
    from fancy123.backbones.views_file import has_views
    if cfg.views is False:
        return set()
    if cfg.views or cfg.run:
        return {"views"}
    folder = sample_folder(cfg)
    return {"views"} if folder is not None and has_views(folder) else set()


def unique3d(cfg, ctx):
    from .importer import unique3d_backbone
    return unique3d_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("unique3d", unique3d, "Unique3D outputs (one GLB, linear vertex colours; views from its run mode), "
             "imported or generated", config=Unique3DConfig, provides=provides, refuses=REFUSES)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(UNIQUE3D)
