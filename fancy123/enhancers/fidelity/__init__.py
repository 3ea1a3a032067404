"""The ``fidelity`` enhancer (paper sec. 3.4): Jacobian-field deformation toward the input image,
then input unprojection.

This file stays light (the registry imports :class:`FidelityConfig` at start-up): the
torch-heavy names load on first use.
"""
from __future__ import annotations

import importlib

from .config import FidelityConfig

_LAZY = {"DeformResult": ".deform", "deform_to_input": ".deform", "fidelity_enhancer": ".enhancer"}

__all__ = ["FidelityConfig", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
