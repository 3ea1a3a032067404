"""The ``fidelity`` enhancer (paper sec. 3.4): Jacobian-field deformation toward the input image,
then input unprojection.

This file stays light (the registry imports :class:`FidelityConfig` at start-up): the
torch-heavy names load on first use.
"""
from __future__ import annotations

from ...lazy import lazy_getattr
from .config import FidelityConfig

_LAZY = {"DeformResult": ".deform", "deform_to_input": ".deform", "fidelity_enhancer": ".enhancer"}

__all__ = ["FidelityConfig", *_LAZY]

__getattr__ = lazy_getattr(__name__, _LAZY)
