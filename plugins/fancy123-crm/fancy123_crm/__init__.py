"""Fancy123 backbone plugin for CRM (thu-ml/CRM).

Import mode reads what CRM's ``run.py --outdir DIR/`` writes: ``pixel_images.png`` (six
orthographic views on grey 127), ``output3d.zip`` (textured OBJ) and ``preprocessed_image.png``
(the input as CRM saw it)::

    fancy123 backbone=crm backbone.outputs=out backbone.sample=kunkun
    fancy123 backbone=crm backbone.run=true backbone.package_path=~/CRM backbone.outputs=out \\
        backbone.sample=kunkun input=photo.png device=cuda

Settings: :class:`CRMConfig`; the convention: :mod:`fancy123_crm.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import CRM


@dataclass
class CRMConfig(InputPictureSettings):
    """CRM's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "the folder CRM's run.py wrote into (its --outdir), or the parent of one "
                                      "folder per sample; run mode writes there too")
    sample: str = param("", "the sample's folder inside outputs (empty: outputs holds the files itself)")
    run: bool = param(False, "generate the sample first by calling CRM's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned CRM repository (holds model/, libs/, configs/)")
    weights: str | None = param(None, "folder holding CRM.pth, pixel-diffusion.pth and ccm-diffusion.pth "
                                      "(Zhengyi/CRM); null = the Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    scale: float = param(5.0, "run mode: guidance scale (run.py --scale)", gt=0)
    step: int = param(50, "run mode: sampling steps (run.py --step)", ge=1)
    convention: str = param("crm", "the convention of CRM's files (fixed)", choices=["crm"])
    input: str | None = param(None, "the input picture (RGBA); null = the sample's preprocessed_image.png (alpha "
                                    "from its grey background)", follows="${input}")


def crm(cfg, ctx):
    from .importer import crm_backbone
    return crm_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("crm", crm, "CRM outputs (six orthographic views, zipped textured OBJ), imported or generated",
             config=CRMConfig, provides={"views"})


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(CRM)
