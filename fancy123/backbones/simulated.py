"""The ``simulated`` backbone: a real scanned object with a backbone's defects simulated.

No backbone weights exist here, so evaluation uses ground-truth (GT) scans and simulates,
seeded, the three faults the paper names (SPEC section 5; simulators in :mod:`.defects`):

1. MV images: GT renders at the convention's MV cameras (on its background colour, alpha
   kept), each warped by its own smooth random displacement field of RMS ``mv_warp_px``
   pixels; GT world-space normal maps warped by the same field.
2. Mesh: the GT re-meshed (winding number + marching cubes, about ``remesh_faces`` faces)
   and smoothly distorted by ``distort`` (squeezed across the input view, bulged).
3. Colours: the GT texture at the closest GT surface point of each new vertex (taken before
   the distortion), low-pass filtered over the mesh by ``blur``.

The input image is a clean antialiased GT render. Everything is in the backbone's
input-relative frame: the GT is rotated about Y so the input camera sits at azimuth 0 (and,
for conventions with relative elevation, tilted so it sits at elevation 0); the returned
ground truth is in that frame too. ``state.input_camera`` is None (a real backbone does not
know the input elevation); the true one is ``eval_info["input_camera"]``.

Settings: :class:`fancy123.backbones.config.SimulatedBackboneConfig` (``backbone.<key>``).
"""
from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping
from pathlib import Path

import torch

from .. import paths
from ..cameras import Cameras
from ..components import RunResult, StageContext
from ..config import validate
from ..conventions import Convention, get_convention
from ..io.mesh import load_gso_object
from ..render import render_normals, render_rgba
from ..state import InputError, Mesh, State, Views
from . import defects
from .config import SimulatedBackboneConfig

log = logging.getLogger(__name__)

def input_frame_rotation(conv: Convention, elevation: float, azimuth: float) -> torch.Tensor:
    """(3, 3) rotation taking the GT frame to the backbone's input-relative frame.

    About Y by ``-azimuth`` (the input camera moves to azimuth 0); when the convention's
    elevation is relative, the input camera's own rotation (it moves to +Z, elevation 0)."""
    if conv.elevation_absolute:
        a = torch.deg2rad(torch.tensor(-float(azimuth), dtype=torch.float64))
        c, s = torch.cos(a), torch.sin(a)
        return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float64).float()
    cam = Cameras.from_orbit([elevation], [azimuth], 1.0, 8, fov_y_deg=30.0, dtype=torch.float64)
    return cam.world_to_cam[0, :3, :3].float()


def simulated_backbone(cfg: SimulatedBackboneConfig | Mapping | None, ctx: StageContext) -> RunResult:
    """Build the simulated backbone's first state and its ground truth. ``cfg``: the settings
    (a mapping of some of them is checked and completed with the defaults; None: the defaults)."""
    cfg = cfg if isinstance(cfg, SimulatedBackboneConfig) else validate(cfg, SimulatedBackboneConfig, "backbone")
    conv = get_convention(cfg.convention)
    folder = Path(cfg.object) if cfg.object else paths.EXAMPLE_OBJECT
    if not folder.is_dir():
        raise InputError(f"backbone.object: {folder} is not a folder (expected GSO layout: model.obj + texture)")
    renderer = ctx.renderer
    gen = torch.Generator().manual_seed(cfg.seed)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    # ground truth in the input-relative frame
    gt = load_gso_object(folder)
    rot = input_frame_rotation(conv, cfg.input_elevation, cfg.input_azimuth)
    gt = gt.with_(vertices=gt.vertices @ rot.T)
    in_elev = cfg.input_elevation if conv.elevation_absolute else 0.0
    input_camera = conv.input_cameras(elevation=in_elev, azimuth=0.0, res=cfg.input_res)
    view_res = cfg.view_res or conv.view_res
    mv_cameras = conv.mv_cameras(view_res)
    timings["load"] = time.perf_counter() - t0

    # clean input image; MV images and normals warped by one field per view
    t = time.perf_counter()
    with torch.no_grad():
        input_image = render_rgba(gt, input_camera, background=conv.background, renderer=renderer)[0]
        mv = render_rgba(gt, mv_cameras, background=conv.background, renderer=renderer)
        normals = render_normals(gt, mv_cameras, space="world", renderer=renderer)
        disp = defects.smooth_warp_fields(len(mv_cameras), (view_res, view_res), cfg.mv_warp_px,
                                          cfg.mv_warp_nodes, gen)
        if cfg.mv_warp_px > 0:
            mv = defects.warp_images(mv, disp).clamp(0, 1)
            normals = torch.nn.functional.normalize(defects.warp_images(normals, disp), dim=-1, eps=1e-12)
    timings["render"] = time.perf_counter() - t

    # initial mesh: new triangulation, colours from the GT (blurred), then distortion
    t = time.perf_counter()
    verts, faces, grid_n = defects.winding_number_remesh(gt.vertices.numpy(), gt.faces.numpy(),
                                                         cfg.remesh_faces)
    timings["remesh"] = time.perf_counter() - t
    t = time.perf_counter()
    verts_t = torch.from_numpy(verts)
    faces_t = torch.from_numpy(faces)
    colors = defects.transfer_colors(gt, verts)
    colors = defects.blur_colors(colors, verts_t, faces_t, cfg.blur).clamp(0, 1)
    distorted = defects.distort_vertices(verts_t, cfg.distort, gen)
    mesh = Mesh(distorted.contiguous(), faces_t, colors)
    timings["colors_distort"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    log.info("simulated backbone: %s, %d faces (grid %d^3), timings %s", folder.name, mesh.num_faces, grid_n,
             {k: round(v, 2) for k, v in timings.items()})

    dev = ctx.device
    state = State(input_image=input_image.to(dev), mesh=mesh.to(dev), convention=conv.name,
                  views=Views(mv.to(dev), mv_cameras.to(dev), normals.to(dev)), input_camera=None)
    eval_info = {
        "input_camera": input_camera.to(dev),
        "object": str(folder),
        "frame_rotation": rot,
        "mv_warp_fields": disp,
        "undistorted_vertices": verts_t,
        "remesh_grid": grid_n,
        "params": dataclasses.asdict(cfg),
        "timings": timings,
    }
    return RunResult(state=state, ground_truth=gt.to(dev), eval_info=eval_info)
