"""The ``appearance`` enhancer (paper sec. 3.3): 2D deformation of the MV images, then unprojection.

Modules: :mod:`.config` (the settings), :mod:`.field` (offset grids, warps, the fixed bilinear
lookup), :mod:`.samples` (the point sets the loop looks up), :mod:`.losses`, :mod:`.optimize`
(the Adam loop) and :mod:`.enhancer` (the hook and the library entry points). This file stays
light (the registry imports :class:`AppearanceConfig` at start-up): the torch-heavy names load
on first use.
"""
from __future__ import annotations

from ...lazy import lazy_getattr
from .config import AppearanceConfig

_LAZY = {"appearance_enhancer": ".enhancer", "enhance_appearance": ".enhancer", "optimize_fields": ".enhancer",
         "AppearanceResult": ".enhancer", "dense_field": ".enhancer", "warp": ".enhancer",
         "smoothness": ".enhancer", "grid_size": ".enhancer", "with_prior": ".enhancer"}

__all__ = ["AppearanceConfig", *_LAZY]

__getattr__ = lazy_getattr(__name__, _LAZY)
