"""Settings of a run that belong to no component: the input picture, the device, the seed and
what to write (``fancy123 <key>=<value>``). Their defaults reach Hydra as the ConfigStore entry
``run_defaults`` (``conf/config.yaml`` lists it); the components' settings sit beside their code.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..config import param, section


@dataclass
class OutputConfig:
    """What a run writes besides ``mesh.glb`` (``output.<key>``)."""

    stages: bool = param(True, "write stages/NN_<stage>.glb after each stage")
    report: bool = param(True, "write report.png (input, then every stage from three views)")
    report_res: int = param(256, "render size of each report tile (pixels)", ge=16)
    turntable: bool = param(True, "write turntable.gif: the backbone's mesh and the final one turning side by "
                                  "side about the vertical axis, from the input view on (the found input camera; "
                                  "without a camera search the convention's input view, elevation 0)")
    turntable_frames: int = param(24, "frames of turntable.gif per turn (tiles of report_res pixels)", ge=2, le=360)
    frame: str = param("project", "frame of mesh.glb: project (Y up, input view from +Z) or backbone (the "
                                  "backbone's own file frame and scale, State.backbone_frame; stages/ and the "
                                  "report stay in the project frame)", choices=["project", "backbone"])


@dataclass
class RunConfig:
    """The top level of ``fancy123``'s config (besides ``backbone``, ``enhancers``, ``renderer``)."""

    input: str | None = param(None, "the input picture (RGBA PNG); backbones that need one read it")
    input_res: int = param(512, "side of the recentred input image (pixels)", ge=16)
    input_background_removal: str | None = param(None, "null (the picture must be RGBA) or rembg (a u2net-format "
                                                       "ONNX model run by onnxruntime; never downloaded)",
                                                 choices=["rembg"])
    input_background_model: str | None = param(None, "the background-removal model file; null = rembg's cache "
                                                     "($U2NET_HOME or ~/.u2net)/u2net.onnx")
    device: str = param("auto", "torch device of the run", pattern=r"auto|cpu|cuda(:\d+)?",
                        accepts="one of auto, cpu, cuda, cuda:N")
    seed: int = param(0, "seed of torch (and of the simulated backbone's defects)", ge=0)
    progress: bool = param(True, "progress bars in long loops")
    output: OutputConfig = section(OutputConfig, "what to write")
