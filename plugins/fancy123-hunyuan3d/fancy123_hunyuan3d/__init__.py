"""Fancy123 backbone plugin for Hunyuan3D-2 (Tencent/Hunyuan3D-2): shape, optionally painted.

Import mode reads a sample folder as Hunyuan3D-2's minimal_demo.py (``mesh.glb``,
``texture.glb``) or its Gradio app (``white_mesh.glb``, ``textured_mesh.glb``) leaves it::

    fancy123 backbone=hunyuan3d backbone.outputs=hy_out backbone.sample=lion input=lion.png
    fancy123 backbone=hunyuan3d backbone.run=true backbone.outputs=out \\
        backbone.package_path=~/Hunyuan3D-2 input=photo.png

Settings: :class:`Hunyuan3DConfig`; the convention: :mod:`fancy123_hunyuan3d.convention`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import fancy123
from fancy123.backbones.config import InputPictureSettings
from fancy123.config import param

from .convention import HUNYUAN3D

VIEWS_FILE = "fancy123_views.png"
# textured first (minimal_demo.py, Gradio app), then the shapes
MESH_NAMES = ("texture.glb", "textured_mesh.glb", "mesh.glb", "white_mesh.glb")


@dataclass
class Hunyuan3DConfig(InputPictureSettings):
    """Hunyuan3D-2's outputs, imported (``backbone.outputs``) or generated (``backbone.run=true``)."""

    outputs: str | None = param(None, "folder holding one folder per sample; run mode writes <sample>/ there")
    sample: str = param("0", "the sample's folder inside outputs")
    mesh_name: str | None = param(None, "the GLB to read; null = the first of texture.glb, textured_mesh.glb, "
                                        "mesh.glb, white_mesh.glb", pattern=r"[^/\\]+\.glb",
                                  accepts="a .glb file name inside the sample folder")
    views: bool | None = param(None, "use the views file fancy123_views.png/.json in the sample folder: "
                                     "null = when present, true = required, false = never")
    run: bool = param(False, "generate the sample first by calling Hunyuan3D-2's own code (then import it)")
    package_path: str | None = param(None, "folder of the cloned Hunyuan3D-2 repository (holds hy3dgen/); "
                                           "null = importable")
    weights: str | None = param(None, "folder of tencent/Hunyuan3D-2 (hunyuan3d-dit-v2-0/, hunyuan3d-paint-v2-0/, "
                                      "hunyuan3d-delight-v2-0/); null = $HY3DGEN_MODELS, ~/.cache/hy3dgen or the "
                                      "Hugging Face cache")
    allow_download: bool = param(False, "let the upstream code download missing weights")
    texture: bool = param(True, "run mode: paint the shape (Hunyuan3DPaintPipeline); false = shape only")
    steps: int = param(30, "run mode: shape diffusion steps (minimal_demo.py num_inference_steps)", ge=1)
    max_faces: int = param(40000, "run mode: FaceReducer's face budget before painting", ge=100)
    view_res: int = param(512, "run mode: side of each saved paint view", ge=16)
    seed: int = param(2025, "run mode: shape generator seed (minimal_demo.py)", ge=0, follows="${seed}")
    convention: str = param("hunyuan3d", "the convention of Hunyuan3D-2's files (fixed)", choices=["hunyuan3d"])
    input: str | None = param(None, "the input picture (RGBA); null = the sample folder's input.png (run mode "
                                    "saves it)", follows="${input}")


def provides(cfg) -> set[str]:
    """MV images when <outputs>/<sample>/fancy123_views.png + .json is there (painting run writes it) or views=true."""
    if cfg.views is False:
        return set()
    if cfg.views or (cfg.run and cfg.texture):
        return {"views"}
    if cfg.run:
        return set()
    return {"views"} if cfg.outputs and (Path(cfg.outputs) / cfg.sample / VIEWS_FILE).is_file() else set()


def hunyuan3d(cfg, ctx):
    from .importer import hunyuan3d_backbone
    return hunyuan3d_backbone(cfg, ctx)


@fancy123.hookimpl
def fancy123_register_backbones(register):
    register("hunyuan3d", hunyuan3d, "Hunyuan3D-2 outputs (shape GLB, optionally painted; Y up, front +Z), "
             "imported or generated", config=Hunyuan3DConfig, provides=provides)


@fancy123.hookimpl
def fancy123_register_conventions(register):
    register(HUNYUAN3D)
