"""Built-in backbones: ``mesh`` and ``simulated``."""
from ..backbones.config import MeshBackboneConfig, SimulatedBackboneConfig
from ..hookspecs import hookimpl


def mesh(cfg, ctx):
    from ..backbones.mesh import mesh_backbone
    return mesh_backbone(cfg, ctx)


def simulated(cfg, ctx):
    from ..backbones.simulated import simulated_backbone
    return simulated_backbone(cfg, ctx)


def mesh_provides(cfg) -> set[str]:
    """MV images when backbone.views is set, normal maps when backbone.normals is."""
    return {part for part, key in (("views", "views"), ("normals", "normals")) if getattr(cfg, key, None)}


@hookimpl
def fancy123_register_backbones(register):
    register("mesh", mesh, "a mesh and MV images produced elsewhere, in a backbone's layout", config=MeshBackboneConfig,
             provides=mesh_provides)
    register("simulated", simulated, "ground-truth scan with seeded backbone defects (evaluation)",
             config=SimulatedBackboneConfig, provides={"views", "normals"})
