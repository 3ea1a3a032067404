"""Built-in renderers: ``torch`` (CPU and CUDA) and ``nvdiffrast`` (CUDA, when installed)."""
from pathlib import Path

from ..hookspecs import hookimpl


def torch_renderer(cfg=None):
    from ..render.torch_backend import TorchRenderer
    return TorchRenderer()


def nvdiffrast_renderer(cfg=None):
    from ..render.nvdiffrast_backend import NvdiffrastRenderer
    return NvdiffrastRenderer()


@hookimpl
def fancy123_register_renderers(register):
    register("torch", torch_renderer, "torch rasteriser, numba triangle search (default)")
    register("nvdiffrast", nvdiffrast_renderer, "NVIDIA nvdiffrast, when importable")


@hookimpl
def fancy123_config_dirs():
    return [str(Path(__file__).resolve().parent.parent / "render" / "conf")]
