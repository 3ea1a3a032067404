"""The ``camera_search`` enhancer: the input image's camera in the backbone's frame (SPEC section 4).

This file stays light (the registry imports :class:`CameraSearchConfig` at start-up, on every
CLI start): the torch-heavy names load on first use.
"""
from __future__ import annotations

from ...lazy import lazy_getattr
from .config import CameraSearchConfig

_LAZY = {"camera_search_enhancer": ".enhancer", "find_input_camera": ".enhancer", "CameraEstimate": ".search",
         "make_cameras": ".search", "search_camera": ".search"}

__all__ = ["CameraSearchConfig", *_LAZY]

__getattr__ = lazy_getattr(__name__, _LAZY)
