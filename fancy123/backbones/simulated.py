"""The ``simulated`` backbone: a real scanned object with a backbone's defects simulated.

No backbone weights exist here, so evaluation uses ground-truth (GT) scans and simulates,
seeded, what single-image-to-3D backbones get wrong (SPEC section 5; every default and why:
``docs/simulated.md``). Each named defect draws from its own random stream
(:func:`.defects.defect_rng`: seed, object name, defect name) and 0 turns it off:

1. MV images (:mod:`.view_defects`): GT renders at the convention's MV cameras, then per view
   a detail-contrast perturbation (``mv_detail_noise``) and a colour gain / offset / white
   balance (``mv_color_jitter``) of the object, composited on the convention's background,
   misaligned by a smooth (``mv_warp_px``) plus a fine (``mv_warp_fine_px``) random field,
   rounded to 8 bits, and given alpha from the background exactly as the ``mesh`` backbone
   reads a saved grid (:func:`fancy123.io.images.alpha_from_background`).
2. MV normal maps: GT world-space normals warped by their view's field composed with a
   residual field of their own (``normal_residual_px``), then tilted by smooth angular noise
   (``normal_noise_deg``).
3. Mesh (:mod:`.defects`): the GT re-meshed (winding number + marching cubes, about
   ``remesh_faces`` faces), its relief smoothed away with the volume kept
   (``geometry_smooth``), its depth along the input view compressed (``flatten``) and
   smoothly squeezed and bulged (``distort``).
4. Colours: the GT texture at the closest GT surface point of each re-meshed vertex (before
   any shape defect), low-pass filtered over the mesh by ``blur``.

The input image is a clean antialiased GT render. Everything is in the backbone's frame:
for conventions with relative azimuth (InstantMesh) the GT is rotated about Y so the input
camera sits at azimuth 0 (and, for conventions with relative elevation, tilted so it sits at
elevation 0); with absolute angles (LGM, CRM, Unique3D) the GT frame is kept, so the input
camera stays at ``input_azimuth`` and there is an azimuth to find. The squeeze of ``distort``
is always across the input view (applied in the input-relative frame). Objects are scaled to
the convention's ``object_radius`` (1 for InstantMesh; LGM frames them smaller), every defect
staying relative to the object's size. The returned ground truth is in the backbone's frame
too. ``state.input_camera`` is None (a real backbone does not know the input elevation). The
truth behind every defect (the input camera, the warp fields, the clean views and normals, the
mesh before its shape defects) is in ``eval_info``, which only evaluation reads.

Settings: :class:`fancy123.backbones.config.SimulatedBackboneConfig` (``backbone.<key>``).
"""
from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .. import paths
from ..cameras import Cameras
from ..components import RunResult, StageContext
from ..config import validate
from ..conventions import Convention, get_convention
from ..io.images import alpha_from_background
from ..io.mesh import load_gso_object
from ..render import render_normals, render_rgba
from ..state import InputError, Mesh, State, Views
from . import defects, view_defects
from .config import SimulatedBackboneConfig

log = logging.getLogger(__name__)


def keeps_azimuth(conv: Convention) -> bool:
    """Whether the backbone's frame keeps the input camera's azimuth (both angles absolute)."""
    return conv.azimuth_absolute and conv.elevation_absolute


def rotation_about_y(degrees: float) -> torch.Tensor:
    """(3, 3) float32 rotation about +Y by ``degrees`` (camera_position's azimuth grows with it)."""
    a = torch.deg2rad(torch.tensor(float(degrees), dtype=torch.float64))
    c, s = torch.cos(a), torch.sin(a)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float64).float()


def unit_frame(conv: Convention) -> Convention:
    """The convention with its cameras moved (orthographic: its view widened) by
    ``1 / object_radius``: they see a unit-radius object as the backbone's see one of
    ``object_radius`` (radius 1: the same cameras)."""
    r = float(conv.object_radius)
    return dataclasses.replace(conv, distance=conv.distance / r, input_distance=conv.input_distance / r,
                               ortho_extent=None if conv.ortho_extent is None else conv.ortho_extent / r)


def input_frame_rotation(conv: Convention, elevation: float, azimuth: float) -> torch.Tensor:
    """(3, 3) rotation taking the GT frame to the backbone's frame.

    Both angles absolute: the identity (the input camera stays at ``azimuth``). Relative azimuth:
    about Y by ``-azimuth`` (the input camera moves to azimuth 0); when the convention's elevation
    is relative too, the input camera's own rotation (it moves to +Z, elevation 0)."""
    if keeps_azimuth(conv):
        return torch.eye(3)
    if conv.elevation_absolute:
        return rotation_about_y(-float(azimuth))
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
    rng = {name: defects.defect_rng(cfg.seed, folder.name, name) for name in DEFECT_STREAMS}
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    # ground truth in the input-relative frame
    gt = load_gso_object(folder)
    rot = input_frame_rotation(conv, cfg.input_elevation, cfg.input_azimuth)
    gt = gt.with_(vertices=gt.vertices @ rot.T)
    in_elev = cfg.input_elevation if conv.elevation_absolute else 0.0
    in_azim = float(cfg.input_azimuth) if keeps_azimuth(conv) else 0.0
    # everything is simulated on the unit-radius GT, seen by cameras 1/object_radius as far, which
    # sees the same pictures as the backbone's cameras see an object of its own size; the shapes
    # are scaled to the backbone's frame at the end (the defects' sizes stay relative to the object)
    unit = unit_frame(conv)
    input_camera = unit.input_cameras(elevation=in_elev, azimuth=in_azim, res=cfg.input_res)
    view_res = cfg.view_res or conv.view_res
    mv_cameras = unit.mv_cameras(view_res)
    timings["load"] = time.perf_counter() - t0

    t = time.perf_counter()
    with torch.no_grad():
        input_image = render_rgba(gt, input_camera, background=conv.background, renderer=ctx.renderer)[0]
        views, normals, truth = _simulated_views(gt, mv_cameras, conv, cfg, rng, ctx.renderer)
    timings["views"] = time.perf_counter() - t

    # initial mesh: new triangulation, colours from the GT (blurred), then the shape defects
    t = time.perf_counter()
    verts, faces, grid_n = defects.winding_number_remesh(gt.vertices.numpy(), gt.faces.numpy(),
                                                         cfg.remesh_faces)
    timings["remesh"] = time.perf_counter() - t
    t = time.perf_counter()
    verts_t = torch.from_numpy(verts)
    faces_t = torch.from_numpy(faces)
    colors = defects.transfer_colors(gt, verts)
    colors = defects.blur_colors(colors, verts_t, faces_t, cfg.blur).clamp(0, 1)
    shaped = defects.smooth_geometry(verts_t, faces_t, cfg.geometry_smooth)
    shaped = defects.flatten_depth(shaped, cfg.flatten, input_camera.centers[0])
    shaped = _distort_across_input(shaped, cfg.distort, rng["distort"], in_azim)
    # to the backbone's frame and cameras (radius 1: x * 1.0 is x, the same numbers as ever)
    r = float(conv.object_radius)
    shaped, verts_t, gt = shaped * r, verts_t * r, gt.with_(vertices=gt.vertices * r)
    input_camera = conv.input_cameras(elevation=in_elev, azimuth=in_azim, res=cfg.input_res)
    mv_cameras = conv.mv_cameras(view_res)
    mesh = Mesh(shaped.float().contiguous(), faces_t, colors)
    timings["mesh_defects"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    log.info("simulated backbone: %s, %d faces (grid %d^3), timings %s", folder.name, mesh.num_faces, grid_n,
             {k: round(v, 2) for k, v in timings.items()})

    dev = ctx.device
    state = State(input_image=input_image.to(dev), mesh=mesh.to(dev), convention=conv.name,
                  views=Views(views.to(dev), mv_cameras.to(dev), normals.to(dev)), input_camera=None)
    eval_info = {
        "input_camera": input_camera.to(dev),
        "object": str(folder),
        "frame_rotation": rot,
        **truth,
        "undistorted_vertices": verts_t.clone(),  # copies: the state never aliases the truth
        "remesh_grid": grid_n,
        "params": dataclasses.asdict(cfg),
        "timings": timings,
    }
    return RunResult(state=state, ground_truth=gt.to(dev), eval_info=eval_info)


def _distort_across_input(vertices: torch.Tensor, amount: float, rng: np.random.Generator,
                          input_azimuth: float) -> torch.Tensor:
    """:func:`.defects.distort_vertices` in the input-relative frame (its squeeze is across the
    input view), for a frame whose input camera sits at ``input_azimuth``. (V, 3) -> (V, 3)."""
    if input_azimuth == 0.0:  # the frame is input-relative already (bit-identical path)
        return defects.distort_vertices(vertices, amount, rng)
    to_input = rotation_about_y(-input_azimuth).to(vertices)
    return defects.distort_vertices(vertices @ to_input.T, amount, rng) @ to_input


# one random stream each (defects.defect_rng); a defect's stream is never shared
DEFECT_STREAMS = ("mv_warp", "mv_warp_fine", "mv_color_jitter", "mv_detail_noise", "normal_residual",
                  "normal_noise", "distort")


def _simulated_views(gt: Mesh, cameras: Cameras, conv: Convention, cfg: SimulatedBackboneConfig,
                     rng: dict[str, np.random.Generator], renderer) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """The MV images (N, H, W, 4) and normal maps (N, H, W, 3) a backbone would hand over, and
    the truth behind their defects (for ``eval_info``)."""
    n = len(cameras)
    res = tuple(cameras.resolution)
    clean = render_rgba(gt, cameras, background=(0.0, 0.0, 0.0), renderer=renderer)  # premultiplied
    bg = torch.tensor(conv.background, dtype=clean.dtype, device=clean.device)
    premul, cover = clean[..., :3], clean[..., 3:]
    true_normals = render_normals(gt, cameras, space="world", renderer=renderer)

    # what the diffusion model paints: its own fine detail and colour balance per view
    premul = view_defects.perturb_detail(rng["mv_detail_noise"], premul, cover, cfg.mv_detail_noise)
    premul = view_defects.color_jitter(rng["mv_color_jitter"], premul, cover, cfg.mv_color_jitter)
    rgb = premul + (1 - cover) * bg

    # where it paints it: a smooth and a fine misalignment, one field per view
    smooth = view_defects.warp_fields(rng["mv_warp"], n, res, cfg.mv_warp_px, view_defects.SMOOTH_CYCLES)
    fine = view_defects.warp_fields(rng["mv_warp_fine"], n, res, cfg.mv_warp_fine_px,
                                    view_defects.fine_cycles(cfg.mv_warp_fine_cycles))
    warp = smooth + fine
    if cfg.mv_warp_px > 0 or cfg.mv_warp_fine_px > 0:
        rgb = view_defects.warp_images(rgb, warp)
    # the grid as saved (8 bits), its alpha as the mesh backbone reads it from a saved grid
    rgb = view_defects.quantize_8bit(rgb)
    images = torch.cat([rgb, alpha_from_background(rgb, conv.background)[..., None]], -1)

    # normal maps predicted from those views: their misalignment only roughly, and noisy
    residual = view_defects.warp_fields(rng["normal_residual"], n, res, cfg.normal_residual_px,
                                        view_defects.SMOOTH_CYCLES)
    normal_warp = view_defects.compose_warps(warp, residual)
    normals = true_normals
    if bool(normal_warp.ne(0).any()):
        normals = F.normalize(view_defects.warp_images(normals, normal_warp), dim=-1, eps=1e-12)
    normals = view_defects.perturb_normals(rng["normal_noise"], normals, cfg.normal_noise_deg,
                                           cfg.normal_noise_scale)
    truth = {
        "mv_warp_fields": warp,  # view k's pixel p shows the clean render at p + warp[k, p]
        "mv_warp_smooth": smooth,
        "mv_warp_fine": fine,
        "normal_warp_fields": normal_warp,  # the same for the normal maps
        "mv_clean_images": torch.cat([clean[..., :3] + (1 - cover) * bg, cover], -1),  # GT on bg, coverage
        "mv_true_normals": true_normals.clone(),
    }
    return images, normals, truth
