"""The ``geometry`` enhancer (SPEC section 4, "Geometry refinement"): vertex positions optimised so
that the mesh's rendered normals and silhouettes match the MV normal maps, with isotropic
remeshing between rounds (``docs/geometry.md``).

This file stays light (the registry imports :class:`GeometryConfig` at start-up): the
torch-heavy names load on first use.
"""
from __future__ import annotations

from ...lazy import lazy_getattr
from .config import GeometryConfig

_LAZY = {"RefineResult": ".optimize", "refine_geometry": ".optimize", "geometry_enhancer": ".enhancer",
         "remesh": ".remesh", "transfer_attributes": ".remesh", "mesh_quality": ".remesh"}

__all__ = ["GeometryConfig", *_LAZY]

__getattr__ = lazy_getattr(__name__, _LAZY)
