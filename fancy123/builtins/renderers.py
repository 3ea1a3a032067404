"""Built-in renderers: ``torch`` (CPU and CUDA) and ``nvdiffrast`` (CUDA, when installed)."""
from dataclasses import dataclass

from ..config import param
from ..hookspecs import hookimpl


@dataclass
class TorchRendererConfig:
    """Differentiable rasteriser in torch with a numba triangle-id search (CPU; CUDA tensors work)
    (``renderer=torch``)."""

    cpu_kernels: bool = param(True, "the numba kernels for CPU tensors (false: the plain-torch reference "
                                    "everywhere; same results, slower)")


@dataclass
class NvdiffrastRendererConfig:
    """NVIDIA nvdiffrast (CUDA); needs ``pip install nvdiffrast`` and a GPU. No settings yet
    (``renderer=nvdiffrast``)."""


def torch_renderer(cfg: TorchRendererConfig | None = None):
    from ..render.torch_backend import TorchRenderer
    return TorchRenderer(cfg)


def nvdiffrast_renderer(cfg: NvdiffrastRendererConfig | None = None):
    from ..render.nvdiffrast_backend import NvdiffrastRenderer
    return NvdiffrastRenderer()


@hookimpl
def fancy123_register_renderers(register):
    register("torch", torch_renderer, "torch rasteriser, numba triangle search (default)", config=TorchRendererConfig)
    register("nvdiffrast", nvdiffrast_renderer, "NVIDIA nvdiffrast, when importable", config=NvdiffrastRendererConfig)
