"""Built-in enhancers."""
from ..enhancers.appearance.config import AppearanceConfig
from ..enhancers.unproject import UnprojectConfig
from ..hookspecs import hookimpl


def unproject(state, cfg, ctx):
    from ..enhancers.unproject import unproject_enhancer
    return unproject_enhancer(state, cfg, ctx)


def appearance(state, cfg, ctx):
    from ..enhancers.appearance import appearance_enhancer
    return appearance_enhancer(state, cfg, ctx)


@hookimpl
def fancy123_register_enhancers(register):
    register("unproject", unproject, "direct unprojection of the MV images (ghosting baseline)", config=UnprojectConfig)
    register("appearance", appearance, "2D deformation of MV images, then unprojection (paper sec. 3.3)",
             config=AppearanceConfig)
