"""Evaluating a backbone's real outputs (import mode) over a folder of ground-truth objects.

A backbone whose settings have ``outputs`` and ``sample`` (every backbone plugin's import mode)
is evaluated on what the tool wrote for each object: ``backbone.outputs=DIR`` holds one sample
per object, named as the object's folder. The flow:

1. ``fancy123-eval inputs --data DIR --out INPUTS`` renders each object's input picture at the
   protocol's input camera (:func:`write_inputs`; the paper's: elevation 0, azimuth -30,
   1024^2) as ``INPUTS/<name>.png`` (straight-alpha RGBA) and records the camera in
   ``INPUTS/inputs.json``; the user runs their backbone on exactly those pictures.
2. ``fancy123-eval backbone=<name> backbone.outputs=DIR data.inputs=INPUTS ...`` imports each
   object's sample (``backbone.sample=<name>``, ``input=INPUTS/<name>.png``), runs the
   enhancers, and scores every stage against the scan. The scan never reaches the pipeline:
   evaluation loads it here and moves it into the backbone's frame (:func:`align_ground_truth`)
   from the backbone stage's mesh and input picture only.

Alignment (``eval.align``): ``input_camera`` puts the true input camera where an input-aligned
backbone puts it (azimuth 0; the true elevation when the convention's elevation is absolute,
else 0); ``camera_search`` finds it on the imported mesh (:func:`search_input_camera`: elevation
and azimuth for backbones not posed like the input, in the picture's own optics) and rotates
the scan so the true camera lands on the found one; ``auto`` is the first for input-aligned
conventions, the second otherwise. Then the scan's bounding box is fitted to the imported
mesh's (centre, largest side: the normalisation of the geometry metrics), so the 24 views in
the convention's optics see both at the backbone's scale. The input-view metrics
(``input_iou``, ``input_psnr``) compare each stage's render at the picture's true camera, moved
by the same similarity into the backbone's frame, with the picture as written (not recentred).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from ..cameras import Cameras
from ..state import InputError

log = logging.getLogger(__name__)

INPUTS_FILE = "inputs.json"  # beside the pictures: the camera they were rendered at
# the paper's protocol (SPEC section 5): input rendered 1024^2 at elevation 0, azimuth -30
DEFAULT_ELEVATION, DEFAULT_AZIMUTH, DEFAULT_RES = 0.0, -30.0, 1024
ALIGN_MODES = ("auto", "input_camera", "camera_search")


class MissingOutputs(InputError):
    """An object whose sample the backbone could not import: skipped, one line."""


def is_import_backbone(component) -> bool:
    """Whether a registered backbone imports a tool's outputs (settings ``outputs`` and ``sample``)."""
    cls = getattr(component, "config", None)
    if cls is None or not dataclasses.is_dataclass(cls):
        return False
    names = {f.name for f in dataclasses.fields(cls)}
    return {"outputs", "sample"} <= names


FIT_MARGIN = 1.02  # the scan's bounding sphere (radius 1) stays inside the picture, with a 2% margin


@dataclass(frozen=True)
class InputSet:
    """The input pictures ``fancy123-eval inputs`` wrote and the camera they share.

    Attributes:
        folder: where ``<name>.png`` and ``inputs.json`` are.
        elevation, azimuth: degrees, the camera in the scan's (project) frame, looking at its
            centre from ``distance``, with vertical field of view ``fov_y_deg`` (None:
            orthographic of half-height ``ortho_extent``).
        res: picture side (pixels); convention: whose input optics were taken.
    """

    folder: Path
    elevation: float
    azimuth: float
    distance: float
    fov_y_deg: float | None
    ortho_extent: float | None
    res: int
    convention: str = ""

    def picture(self, name: str) -> Path:
        return self.folder / f"{name}.png"

    def camera(self, res: int | tuple[int, int] | None = None, scale: float = 1.0, dtype=torch.float32) -> Cameras:
        """The pictures' camera in the scan's frame, for a scene scaled by ``scale`` (distance and
        orthographic extent scale with it, so the picture stays the same)."""
        kw = ({"fov_y_deg": self.fov_y_deg} if self.fov_y_deg is not None
              else {"ortho_extent": self.ortho_extent * scale})
        return Cameras.from_orbit([self.elevation], [self.azimuth], self.distance * scale, res or self.res,
                                  dtype=dtype, **kw)

    @classmethod
    def for_convention(cls, folder: str | Path, convention: str, elevation: float, azimuth: float,
                       res: int) -> "InputSet":
        """The convention's input optics, moved back (or widened) where needed so that the whole
        normalised scan (bounding radius 1) is in the picture."""
        from ..conventions import get_convention

        conv = get_convention(convention)
        if conv.input_fov_y_deg is None:
            return cls(Path(folder), elevation, azimuth, conv.input_distance, None,
                       max(float(conv.ortho_extent), FIT_MARGIN), res, convention)
        fit = FIT_MARGIN / math.sin(math.radians(conv.input_fov_y_deg) / 2)
        return cls(Path(folder), elevation, azimuth, max(conv.input_distance, fit), conv.input_fov_y_deg, None,
                   res, convention)

    def record(self) -> dict:
        return {"elevation": self.elevation, "azimuth": self.azimuth, "distance": self.distance,
                "fov_y_deg": self.fov_y_deg, "ortho_extent": self.ortho_extent, "res": self.res,
                "convention": self.convention}

    @classmethod
    def read(cls, folder: str | Path) -> "InputSet":
        folder = Path(folder)
        path = folder / INPUTS_FILE
        if not path.is_file():
            raise InputError(f"data.inputs={folder}: no {INPUTS_FILE} (write the input pictures with "
                             f"`fancy123-eval inputs --data DIR --out {folder}`)")
        try:
            d = json.loads(path.read_text())
            optional = {k: None if d[k] is None else float(d[k]) for k in ("fov_y_deg", "ortho_extent")}
            return cls(folder, float(d["elevation"]), float(d["azimuth"]), float(d["distance"]), res=int(d["res"]),
                       convention=str(d.get("convention", "")), **optional)
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: not a fancy123-eval inputs record ({type(exc).__name__}: {exc})") from None


def render_input(gt, inputs: InputSet, renderer=None) -> torch.Tensor:
    """(res, res, 4) straight-alpha RGBA of the scan ``gt`` (project frame) at the camera of ``inputs``."""
    from ..render import render_rgba

    with torch.no_grad():
        premul = render_rgba(gt, inputs.camera().to(gt.device), background=(0.0, 0.0, 0.0), renderer=renderer)[0]
    a = premul[..., 3:]  # the colour is premultiplied by coverage on black
    rgb = torch.where(a > 1e-4, premul[..., :3] / a.clamp_min(1e-4), torch.zeros_like(premul[..., :3]))
    return torch.cat([rgb.clamp(0, 1), a], -1)


def write_inputs(root: Path, names: list[str], out: Path, convention: str = "instantmesh",
                 elevation: float = DEFAULT_ELEVATION, azimuth: float = DEFAULT_AZIMUTH,
                 res: int = DEFAULT_RES) -> InputSet:
    """Render ``out/<name>.png`` for every object ``root/<name>`` and record the camera in
    ``out/inputs.json`` (every file written atomically)."""
    from ..io.atomic import atomic_write
    from ..io.images import save_image
    from ..io.mesh import load_gso_object

    inputs = InputSet.for_convention(out, convention, elevation, azimuth, res)
    for name in names:
        save_image(render_input(load_gso_object(root / name), inputs), inputs.picture(name))
        log.info("input picture: %s", inputs.picture(name))
    record = {**inputs.record(), "data_root": str(Path(root).resolve()), "names": list(names),
              "frame": "the scan's frame as fancy123.io.load_gso_object loads it (Y up, front toward +Z, "
                       "bounding radius 1); the camera looks at its centre"}
    with atomic_write(Path(out) / INPUTS_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")
    return inputs


def inputs_command(argv: list[str]) -> int:
    """``fancy123-eval inputs --data DIR --out DIR ...``: write the input pictures to feed a backbone."""
    from .runner import object_names

    parser = argparse.ArgumentParser(prog="fancy123-eval inputs",
                                     description="Render each ground-truth object's input picture at the protocol's "
                                                 "input camera, to run a backbone on; evaluate its outputs with "
                                                 "fancy123-eval backbone=NAME backbone.outputs=DIR data.inputs=OUT.")
    parser.add_argument("--data", required=True, type=Path, help="folder of GSO-layout objects (<name>/model.obj)")
    parser.add_argument("--out", required=True, type=Path, help="where <name>.png and inputs.json go")
    parser.add_argument("--names", nargs="+", help="object names (default: every object under --data)")
    parser.add_argument("--backbone", help="use this backbone's convention for the input optics "
                                           "(default: --convention)")
    parser.add_argument("--convention", default="instantmesh", help="input optics (distance, field of view)")
    parser.add_argument("--elevation", type=float, default=DEFAULT_ELEVATION, help="degrees (default %(default)s)")
    parser.add_argument("--azimuth", type=float, default=DEFAULT_AZIMUTH, help="degrees (default %(default)s)")
    parser.add_argument("--res", type=int, default=DEFAULT_RES, help="picture side in pixels (default %(default)s)")
    args = parser.parse_args(argv)
    try:
        if args.res < 16:
            raise InputError(f"--res {args.res}: must be >= 16")
        if not -90 <= args.elevation <= 90:
            raise InputError(f"--elevation {args.elevation}: must be in [-90, 90]")
        convention = backbone_convention(args.backbone) if args.backbone else args.convention
        from ..conventions import get_convention
        get_convention(convention)
        names = object_names(args.data, args.names)
        inputs = write_inputs(args.data, names, args.out, convention, args.elevation, args.azimuth, args.res)
    except InputError as exc:
        print(f"fancy123-eval inputs: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(names)} input pictures ({convention} optics, elevation {args.elevation:g}, azimuth "
          f"{args.azimuth:g}, distance {inputs.distance:.3g}, {args.res} px) -> {args.out}")
    return 0


def backbone_convention(name: str) -> str:
    """The default ``convention`` of a registered backbone's settings."""
    from ..config import defaults
    from ..registry import PluginError, build_registry

    try:
        comp = build_registry().get("backbone", name)
    except PluginError as exc:
        raise InputError(str(exc)) from None
    conv = defaults(comp.config).get("convention") if comp.config is not None else None
    if not isinstance(conv, str):
        raise InputError(f"backbone {name!r} has no convention setting; pass --convention NAME")
    return conv


def _yaw_pitch(conv, elevation: float, azimuth: float) -> torch.Tensor:
    """(3, 3) rotation of the scan frame into an input-aligned backbone's frame: about Y by
    ``-azimuth`` (the input camera moves to azimuth 0); with a relative elevation the input
    camera's own rotation (it moves to +Z, elevation 0)."""
    from ..backbones.simulated import input_frame_rotation

    # a real backbone never knows the scan's azimuth: its input view is its azimuth 0
    return input_frame_rotation(dataclasses.replace(conv, azimuth_absolute=False), elevation, azimuth)


def _orbit_rotation(elevation: float, azimuth: float) -> torch.Tensor:
    """(3, 3) float64 world -> camera rotation of an orbit camera (Y up, looking at the origin)."""
    cam = Cameras.from_orbit([elevation], [azimuth], 1.0, 8, fov_y_deg=30.0, dtype=torch.float64)
    return cam.world_to_cam[0, :3, :3]


def fit_bounding_box(points: torch.Tensor, target: torch.Tensor) -> tuple[float, torch.Tensor]:
    """``(s, t)`` with ``s * points + t`` having ``target``'s bounding-box centre and largest side."""
    lo, hi = points.min(0).values, points.max(0).values
    tlo, thi = target.min(0).values, target.max(0).values
    s = float((thi - tlo).max() / (hi - lo).max().clamp_min(1e-12))
    return s, (tlo + thi) / 2 - s * (lo + hi) / 2


def true_input_camera(inputs: InputSet, rot: torch.Tensor, scale: float, shift: torch.Tensor,
                      res: tuple[int, int], device=None) -> Cameras:
    """The camera the input picture was rendered at (:func:`write_inputs`, the scan frame) moved
    by the similarity ``p -> scale * rot @ p + shift`` that took the scan into the backbone's
    frame: the same picture, seen in that frame."""
    cam = inputs.camera(res, scale, dtype=torch.float64)
    w = cam.world_to_cam.clone()
    turn = w[0, :3, :3] @ rot.double().cpu().T  # camera axes in the backbone's frame
    w[0, :3, :3] = turn
    w[0, :3, 3] = w[0, :3, 3] - turn @ shift.double().cpu()
    cam = dataclasses.replace(cam, world_to_cam=w)
    cam = dataclasses.replace(cam, world_to_cam=cam.world_to_cam.float(), projection=cam.projection.float())
    return cam if device is None else cam.to(device)


def surface_frame(mesh) -> tuple[torch.Tensor, float]:
    """Rotation-invariant placement of a mesh: the area-weighted centroid of its faces (3,) and
    the area-weighted RMS distance of the face centroids from it (float64)."""
    v = mesh.vertices.detach().double().cpu()
    tri = v[mesh.faces.cpu()]
    area = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).norm(dim=-1)
    w = area / area.sum().clamp_min(1e-30)
    centres = tri.mean(1)
    c = (w[:, None] * centres).sum(0)
    return c, float((w * (centres - c).square().sum(-1)).sum().sqrt())


def search_input_camera(scan, mesh, picture: torch.Tensor, conv, inputs: InputSet, cfg, renderer=None):
    """The picture's camera in the frame of ``mesh`` (the backbone's output) and the rotation
    taking the scan's frame to it: ``(estimate, rot)``, found by :func:`search_camera`.

    A copy of the mesh is placed where the turned scan would sit when the picture was rendered
    (its surface centroid and RMS radius matched to the scan's, the rotation kept), rendered in
    the picture's own optics (``inputs``) and compared with the picture as written, so the
    backbone's own scale and centre do not bias the angles. The centroid's place depends on the
    rotation, so a second search starts from the first one's (when the scan's centroid is off its
    origin). ``cfg.mode=auto`` searches the elevation for an input-aligned convention with
    relative azimuth, else elevation and azimuth (the field of view is the picture's, known); the
    fine grid spans at least half the coarse step."""
    from ..enhancers.camera_search import search_camera

    c_m, r_m = surface_frame(mesh)
    c_s, r_s = surface_frame(scan)
    optics = dataclasses.replace(conv, input_distance=inputs.distance, input_fov_y_deg=inputs.fov_y_deg,
                                 ortho_extent=inputs.ortho_extent if inputs.fov_y_deg is None else conv.ortho_extent)
    mode = cfg.mode
    if mode == "auto":
        mode = "elevation" if conv.input_aligned and not conv.azimuth_absolute else "elevation_azimuth"
    # the fine grid covers the coarse grid's gaps (the enhancer's defaults leave +-3 degrees around a
    # 10-degree azimuth grid: up to 2 degrees off for a camera between two coarse points)
    coarse = cfg.elevation_step if mode == "elevation" else max(cfg.elevation_step, cfg.azimuth_step)
    cfg = dataclasses.replace(cfg, mode=mode, fine_span=max(cfg.fine_span, coarse / 2))
    centred = (mesh.vertices.detach().double().cpu() - c_m) * (r_s / max(r_m, 1e-12))
    centre, est, rot = c_s, None, None
    for _ in range(2 if float(c_s.norm()) > 1e-3 * r_s else 1):
        placed = mesh.with_(vertices=(centred + centre).to(mesh.vertices.dtype).to(mesh.device))
        est = search_camera(placed, picture.to(mesh.device), optics, cfg, renderer)
        # camera coordinates agree: scan --(true camera)--> camera --(found camera)^-1--> backbone frame
        rot = _orbit_rotation(est.elevation, est.azimuth).T @ _orbit_rotation(inputs.elevation, inputs.azimuth)
        centre = rot @ c_s
    return est, rot


def align_ground_truth(gt, state, inputs: InputSet, mode: str = "auto", search_cfg=None, renderer=None,
                       res: tuple[int, int] | None = None, picture: torch.Tensor | None = None):
    """The scan ``gt`` (project frame, as :func:`write_inputs` rendered it) in the frame of the
    backbone stage's ``state``, and the input picture's camera there.

    Reads only the backbone's state (its mesh and convention) and the picture, and never hands
    the scan to it. The rotation: ``input_camera`` turns the scan so the true input camera sits
    where an input-aligned backbone puts its input view (azimuth 0; the true elevation when the
    convention's elevation is absolute, else elevation 0); ``camera_search`` finds the picture's
    camera on the mesh (:func:`search_input_camera`) and turns the true one onto it. Then the
    scan's bounding box is fitted to the mesh's (centre, largest side).

    ``picture``: (H, W, 4) the input picture as written (default: the state's input image);
    ``res``: the size the returned camera renders (default the picture's). Returns
    ``(gt_aligned, camera, info)``: ``camera`` the picture's true camera in the backbone's frame
    (:func:`true_input_camera`); ``info`` scalar columns: ``align_scale`` and, with the search,
    ``align_elevation_found``, ``align_azimuth_found``, ``align_confidence``, ``align_iou``."""
    from ..conventions import get_convention
    from ..enhancers.camera_search import CameraSearchConfig

    conv = get_convention(state.convention)
    picture = state.input_image if picture is None else picture
    if mode not in ALIGN_MODES:
        raise InputError(f"eval.align={mode}: must be one of {', '.join(ALIGN_MODES)}")
    if mode == "auto":
        mode = "input_camera" if conv.input_aligned else "camera_search"
    info: dict[str, float] = {}
    if mode == "input_camera":
        rot = _yaw_pitch(conv, inputs.elevation, inputs.azimuth).double()
    else:
        est, rot = search_input_camera(gt, state.mesh, picture, conv, inputs, search_cfg or CameraSearchConfig(),
                                       renderer)
        for note in est.notes:
            log.warning("eval alignment: %s", note)
        info.update(align_elevation_found=est.elevation, align_azimuth_found=est.azimuth,
                    align_confidence=est.confidence, align_iou=est.iou)
    rotated = gt.vertices.detach().double().cpu() @ rot.T
    s, t = fit_bounding_box(rotated, state.mesh.vertices.detach().double().cpu())
    info["align_scale"] = s
    aligned = gt.with_(vertices=(rotated * s + t).to(gt.vertices.dtype).to(gt.device))
    cam = true_input_camera(inputs, rot, s, t, res or tuple(picture.shape[:2]), state.device)
    return aligned.to(state.device), cam, info


def read_picture(path: Path, res: int | None = None) -> torch.Tensor:
    """(H, W, 4) straight-alpha RGBA of an input picture as written (not recentred), reduced to
    ``res`` (premultiplied area average) when it is larger."""
    from ..io.images import read_image

    img = read_image(path)
    if img.shape[-1] != 4:
        raise InputError(f"{path}: the input picture must be RGBA (as fancy123-eval inputs writes it)")
    if res is None or img.shape[0] <= res:
        return img
    pre = torch.cat([img[..., :3] * img[..., 3:], img[..., 3:]], -1).permute(2, 0, 1)[None]
    small = torch.nn.functional.interpolate(pre, size=(res, res), mode="area")[0].permute(1, 2, 0)
    a = small[..., 3:]
    return torch.cat([torch.where(a > 1e-6, small[..., :3] / a.clamp_min(1e-6), 0.0).clamp(0, 1), a], -1)


def sample_files(outputs: Path, name: str) -> list[Path]:
    """Files under ``outputs`` that belong to sample ``name``: some part of their relative path
    is ``name``, ``name.*`` or ``name_*`` (the tools' layouts: ``meshes/<n>.obj``,
    ``images/<n>_normal.png``, ``<n>/mesh.glb``). Hidden files left out; sorted."""
    outputs = Path(outputs)
    if not outputs.is_dir():
        return []

    def mine(part: str) -> bool:
        return part == name or part.startswith(name + ".") or part.startswith(name + "_")

    return sorted(p for p in outputs.rglob("*") if p.is_file()
                  and not any(q.startswith(".") for q in p.relative_to(outputs).parts)
                  and any(mine(q) for q in p.relative_to(outputs).parts))
