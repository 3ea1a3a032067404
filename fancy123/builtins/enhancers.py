"""Built-in enhancers."""
from ..enhancers.appearance.config import AppearanceConfig
from ..enhancers.camera_search.config import CameraSearchConfig
from ..enhancers.fidelity.config import FidelityConfig
from ..enhancers.geometry.config import GeometryConfig
from ..enhancers.input_mse import InputMSEConfig
from ..enhancers.unproject import UnprojectConfig
from ..hookspecs import hookimpl


def unproject(state, cfg, ctx):
    from ..enhancers.unproject import unproject_enhancer
    return unproject_enhancer(state, cfg, ctx)


def geometry(state, cfg, ctx):
    from ..enhancers.geometry import geometry_enhancer
    return geometry_enhancer(state, cfg, ctx)


def appearance(state, cfg, ctx):
    from ..enhancers.appearance import appearance_enhancer
    return appearance_enhancer(state, cfg, ctx)


def camera_search(state, cfg, ctx):
    from ..enhancers.camera_search import camera_search_enhancer
    return camera_search_enhancer(state, cfg, ctx)


def fidelity(state, cfg, ctx):
    from ..enhancers.fidelity import fidelity_enhancer
    return fidelity_enhancer(state, cfg, ctx)


def input_mse(state, cfg, ctx):
    from ..enhancers.input_mse import input_mse_enhancer
    return input_mse_enhancer(state, cfg, ctx)


@hookimpl
def fancy123_register_enhancers(register):
    register("unproject", unproject, "direct unprojection of the MV images (ghosting baseline)", config=UnprojectConfig,
             needs={"views"})
    register("geometry", geometry, "vertex positions fitted to the MV normal maps, with remeshing (SPEC sec. 4)",
             config=GeometryConfig, needs={"views", "normals"})
    register("appearance", appearance, "2D deformation of MV images, then unprojection (paper sec. 3.3)",
             config=AppearanceConfig, needs={"views"})
    register("camera_search", camera_search, "the input image's camera in the backbone's frame, with a confidence",
             config=CameraSearchConfig)
    register("fidelity", fidelity, "Jacobian-field deformation toward the input image, then input unprojection "
             "(paper sec. 3.4)", config=FidelityConfig)
    register("input_mse", input_mse, "vertex colours fitted to the input view by MSE, no deformation (baseline)",
             config=InputMSEConfig)
