"""Settings of the ``geometry`` enhancer (``enhancers.geometry.<name>=...``); no torch."""
from __future__ import annotations

from dataclasses import dataclass

from ...config import param


@dataclass
class GeometryConfig:
    """Optimise vertex positions so that rendered normals and coverage match the MV normal maps
    and silhouettes, remeshing between rounds to keep the triangles well shaped (SPEC section 4)."""

    rounds: int = param(4, "optimisation rounds; the mesh is remeshed after each (0: no change)", ge=0)
    steps: int = param(15, "optimiser steps per round", ge=1)
    opt_res: int = param(160, "render and compare the normal maps at this size (area-downsampled)", ge=16)
    optimizer: str = param("largesteps", "largesteps: Adam (uniform scaling) on u = (I + lambda L) V, the "
                                         "Laplacian-preconditioned steps of Nicolet et al. 2021; adam: plain Adam "
                                         "on the vertex positions", choices=["largesteps", "adam"])
    smoothness: float = param(30.0, "largesteps' lambda (I + lambda L, uniform Laplacian)", ge=0)
    lr: float = param(0.03, "learning rate (world units per step for adam; of u for largesteps)", gt=0)
    lr_decay: float = param(0.99, "learning rate multiplied by this after every step", gt=0, le=1)
    w_normal: float = param(1.0, "weight of MSE(rendered normals, MV normal maps) on the foreground", ge=0)
    w_alpha: float = param(1.0, "weight of MSE(rendered coverage, MV alpha)", ge=0)
    w_expand: float = param(0.1, "weight of the expansion term 0.5 mean ||(v + n).detach() - v||^2 (pushes "
                                 "vertices along their normals)", ge=0)
    # SPEC's weight, for meshes of about 50k faces on a radius-1 object: mean ||L v||^2 grows as the
    # edge length^4, so much coarser meshes need a smaller weight (it shrinks them otherwise)
    w_laplacian: float = param(1e5, "weight of the mean squared umbrella Laplacian of the positions", ge=0)
    target_faces: int = param(0, "face count the remeshing aims at (0: the input mesh's)", ge=0)
    remesh_iterations: int = param(3, "split/collapse/flip/smooth passes of each remeshing", ge=1)
    cpu_threads: int = param(1, "torch threads for the loop on CPU (0 = as is)", ge=0)
