"""Fancy123 backbone plugin for InstantMesh (TencentARC/InstantMesh).

Import mode reads what InstantMesh writes, in the stock ``run.py`` layout (``images/<n>.png``,
``meshes/<n>.obj`` with vertex colours or ``--export_texmap`` OBJ+MTL+PNG) or the Fancy123
paper pipeline's (adds ``images/<n>_normal.png``, so the state has MV normal maps)::

    fancy123 backbone=instantmesh backbone.outputs=outputs/instant-mesh-large backbone.sample=lion input=lion.png
    fancy123 backbone=instantmesh backbone.run=true backbone.package_path=~/InstantMesh \\
        backbone.outputs=out/instant-mesh-large input=photo.png device=cuda

Settings: :class:`InstantMeshConfig`; conventions: :mod:`fancy123_instantmesh.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import INSTANTMESH_FANCY123


@dataclass
class InstantMeshConfig(InputPictureSettings):
    """InstantMesh's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "the folder holding images/ and meshes/ (run.py's <output_path>/<config "
                                      "name>); run mode writes there too")
    sample: str = param("", "the sample's name (run.py names files after the input picture)")
    layout: str = param("auto", "stock (run.py), fancy123 (the paper pipeline: Y-up OBJ, <sample>_normal.png), or "
                                "auto (fancy123 when its extra files are there)", choices=["auto", "stock", "fancy123"])
    run: bool = param(False, "generate the sample first by calling InstantMesh's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned InstantMesh repository (holds src/ and configs/)")
    weights: str | None = param(None, "folder holding diffusion_pytorch_model.bin and <config>.ckpt "
                                      "(TencentARC/InstantMesh); null = the Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    model_config: str = param("instant-mesh-large", "run mode: the config in configs/ (run.py's config argument)")
    diffusion_steps: int = param(75, "run mode: Zero123++ denoising steps (run.py --diffusion_steps)", ge=1)
    seed: int = param(42, "run mode: sampling seed (run.py --seed)", ge=0)
    convention: str = param("instantmesh", "the convention of InstantMesh's files (fixed; the paper layout "
                                           "imports as instantmesh_fancy123)", choices=["instantmesh"])
    input: str | None = param(None, "the input picture (RGBA); null = the paper layout's <sample>_input.png",
                              follows="${input}")


def provides(cfg) -> set[str]:
    """MV images always; MV normal maps too with the paper layout's <sample>_normal.png.

    Both layouts save the MV grid; run mode writes the stock layout (no normals)."""
    from .importer import resolve_layout, sample_files
    if cfg.run or not cfg.outputs or resolve_layout(cfg) != "fancy123":
        return {"views"}
    f = sample_files(cfg.outputs, cfg.sample)
    return {"views", "normals"} if f["normal"].is_file() or f["normal_rgba"].is_file() else {"views"}


def instantmesh(cfg, ctx):
    from .importer import instantmesh_backbone
    return instantmesh_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("instantmesh", instantmesh, "InstantMesh outputs (stock run.py or the Fancy123 pipeline's layout), "
             "imported or generated", config=InstantMeshConfig, provides=provides)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(INSTANTMESH_FANCY123)  # the stock one, ``instantmesh``, is the core's
