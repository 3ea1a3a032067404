"""Built-in backbones: ``mesh`` and ``simulated``."""
from pathlib import Path

from ..hookspecs import hookimpl


def mesh(cfg, ctx):
    from ..backbones.mesh import mesh_backbone
    return mesh_backbone(cfg, ctx)


def simulated(cfg, ctx):
    from ..backbones.simulated import simulated_backbone
    return simulated_backbone(cfg, ctx)


@hookimpl
def fancy123_register_backbones(register):
    register("mesh", mesh, "a mesh and MV images produced elsewhere, in a backbone's layout")
    register("simulated", simulated, "ground-truth scan with seeded backbone defects (evaluation)")


@hookimpl
def fancy123_config_dirs():
    return [str(Path(__file__).resolve().parent.parent / "backbones" / "conf")]
