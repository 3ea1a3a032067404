"""The ``fidelity`` enhancer (paper sec. 3.4): Jacobian-field deformation toward the input image,
then input unprojection."""
from .config import FidelityConfig
from .deform import DeformResult, deform_to_input
from .enhancer import fidelity_enhancer

__all__ = ["DeformResult", "FidelityConfig", "deform_to_input", "fidelity_enhancer"]
