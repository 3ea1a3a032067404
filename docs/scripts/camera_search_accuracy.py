"""Camera-search accuracy and speed on GSO objects (docs/fidelity.md, "Accuracy on 35 GSO objects").

Runs the simulated backbone at its defaults once per (object, input elevation), then the camera
search with each metric on the backbone's mesh and MV views (what the enhancer sees), and prints
one JSON line per search: true and found angles, confidence, IoU, seconds, faces. The evaluation
gives the same columns per object with
``fancy123-eval enhancers=[camera_search] backbone.input_elevation=E`` (slower: it scores every stage).

    python docs/scripts/camera_search_accuracy.py OBJ1,OBJ2,... -10,0,20,40 lpips_alex,mse \\
        ['{"res": 256}'] [--convention lgm] [--azimuth -30] [--backbone '{"mv_color_jitter": 0}']

Each backbone run's mesh is fitted to its MV silhouettes once (``mv_fit_*`` of the settings;
``{"mv_fit_steps": 0}`` searches the mesh as it is) and every metric searches that copy, as
``search_camera`` does inside. ``--convention lgm`` uses LGM's camera layout (registered here
when no installed backbone plugin provides ``lgm``).

``--convention``: the simulated backbone's convention (``instantmesh``: relative azimuth, the
input rotated to azimuth 0; ``lgm``: absolute azimuth, the input kept at ``--azimuth``, default
the backbone's). For conventions that search the azimuth, each line also says whether the found
camera is *equivalent* to the true one: the ground-truth object rendered at the found camera
matches the input (LPIPS-Alex at the search resolution) at least as well as the ground truth
rendered at the best of the four cameras 3 degrees off the truth (elevation or azimuth +-3).
This credits an object that is symmetric about its axis (any azimuth shows the same picture)
and nothing else: the ground truth at the true camera is the input itself, so that reference
would be 0. The lines also carry the symmetric readings of :func:`axis_symmetry`.
"""
import argparse
import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

from fancy123.backbones import defects, simulated
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import Convention, convention_names, framed_radius, get_convention
from fancy123.enhancers.camera_search.config import CameraSearchConfig
from fancy123.enhancers.camera_search.search import (WHITE, make_cameras, render_floor, search_camera, search_metric,
                                                     search_mode, search_proxy, target_images,
                                                     term_confidence)
from fancy123.eval.protocol import camera_azimuth, camera_elevation
from fancy123.render import default_renderer, render_rgba
from fancy123.testing import registered_conventions

# LGM's camera layout (3DTopia/LGM core/options.py: 4 views at elevation 0, azimuths 0/90/180/270,
# radius 1.5, FOV-y 49.1, white), used when no installed backbone plugin registers "lgm"
LGM = Convention(name="lgm", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270), distance=1.5, fov_y_deg=49.1,
                 ortho_extent=None, view_res=256, background=(1.0, 1.0, 1.0), grid=(1, 4), input_distance=1.5,
                 input_fov_y_deg=49.1, elevation_absolute=True, azimuth_absolute=True, foreground_ratio=0.8,
                 object_radius=framed_radius(1.5, 49.1, 0.8))
TOLERANCE = 3.0  # degrees: the azimuth target's tolerance, also the reference of the equivalence check
TURN_STEP = 15.0  # degrees between the turns of the ground truth that test it for symmetry about its axis


def _against_input(gt, input_image, conv, found: tuple[float, float], true: tuple[float, float], res: int):
    """LPIPS-Alex, the input's (res, res, 3) RGB on white and (res, res) alpha, and five cameras:
    the found one, then the four TOLERANCE off the truth (elevation +-, azimuth +-)."""
    from fancy123.metrics.lpips import get_lpips

    target, target_alpha = target_images(input_image, res)
    el, az = true
    cands = [found, (el + TOLERANCE, az), (el - TOLERANCE, az), (el, az + TOLERANCE), (el, az - TOLERANCE)]
    cams = make_cameras(conv, [c[0] for c in cands], [c[1] for c in cands], 1.0, None, res, gt.vertices.device)
    return get_lpips("alex", device=gt.vertices.device), target, target_alpha, cams


def equivalence(gt, input_image, conv, found: tuple[float, float], true: tuple[float, float], res: int,
                renderer) -> dict:
    """LPIPS-Alex of the ground truth at the found camera and at the best camera TOLERANCE off the
    truth, each against the input (composited on white, at ``res``); ``equivalent``: found <= off."""
    lp, target, _, cams = _against_input(gt, input_image, conv, found, true, res)
    with torch.no_grad():
        rgb = render_rgba(gt, cams, background=WHITE, renderer=renderer)[..., :3]
        d = lp(rgb.permute(0, 3, 1, 2) * 2 - 1, (target.permute(2, 0, 1)[None] * 2 - 1).expand(len(cams), -1, -1, -1))
    d = d.cpu().numpy().astype(np.float64)
    return {"lpips_gt_found": round(float(d[0]), 4), "lpips_gt_off": round(float(d[1:].min()), 4),
            "equivalent": bool(d[0] <= d[1:].min())}


def axis_symmetry(gt, mesh, input_image, conv, found: tuple[float, float], true: tuple[float, float], res: int,
                  renderer) -> dict:
    """The issue's reading of "symmetric about its axis", in two parts, each against the input at ``res``:

    * ``shape_symmetric``: the ground truth's outline at the found camera overlaps the input's
      (silhouette IoU) at least as well as its outline at the best camera TOLERANCE off the truth,
      so the shape alone cannot tell the found camera from the true one (a pot turned about its axis);
    * ``mesh_found_le_true``: the backbone's mesh (what the search is given) rendered at the found
      camera matches the input (LPIPS-Alex) at least as well as rendered at the true camera.

    ``symmetric_found`` when both hold.

    A looser reading, reported beside it and not counted: ``turned_within_tolerance`` when the
    ground truth turned about its axis to the found azimuth at the true elevation overlaps the
    input at least as well as the *worst* of the four cameras TOLERANCE off (the turn changes the
    outline no more than a camera the tolerance accepts); ``symmetric_found_loose`` when that,
    ``mesh_found_le_true`` and the elevation within TOLERANCE hold.

    A reading of symmetry as a property of the object, counted beside ``symmetric_found`` in
    docs/fidelity.md (either credits a search):
    ``axis_symmetric`` when the ground truth turned about its axis by *every* multiple of
    TURN_STEP, at the true elevation, overlaps the input at least as well as the worst of the four
    cameras TOLERANCE off (no turn changes the outline more than a camera the tolerance accepts:
    a pot, not a flat spatula whose outline only a small turn leaves alike);
    ``symmetric_found_axis`` when that, ``mesh_found_le_true`` and the elevation within TOLERANCE
    hold."""
    lp, target, target_alpha, cams = _against_input(gt, input_image, conv, found, true, res)
    el, az = true
    turns = az + np.arange(TURN_STEP, 360.0 - 1e-9, TURN_STEP)
    turned = make_cameras(conv, [el] * (1 + len(turns)), [found[1], *turns], 1.0, None, res, gt.vertices.device)
    with torch.no_grad():
        a = torch.cat([render_rgba(gt, c, background=WHITE, renderer=renderer)[..., 3] > 0.5 for c in (cams, turned)])
        b = (target_alpha > 0.5)[None]
        iou = ((a & b).flatten(1).sum(1) / (a | b).flatten(1).sum(1).clamp_min(1)).cpu().numpy().astype(np.float64)
        iou, iou_turned, iou_all_turns = iou[:len(cams)], float(iou[len(cams)]), iou[len(cams) + 1:]
        two = make_cameras(conv, [found[0], el], [found[1], az], 1.0, None, res, gt.vertices.device)
        rgb = render_rgba(mesh, two, background=WHITE, renderer=renderer)[..., :3]
        d = lp(rgb.permute(0, 3, 1, 2) * 2 - 1, (target.permute(2, 0, 1)[None] * 2 - 1).expand(2, -1, -1, -1))
    d = d.cpu().numpy().astype(np.float64)
    shape = bool(iou[0] >= iou[1:].max())
    mesh_ok = bool(d[0] <= d[1])
    turned_ok = bool(iou_turned >= iou[1:].min())
    axis_ok = bool(iou_all_turns.min() >= iou[1:].min())
    return {"gt_iou_found": round(float(iou[0]), 4), "gt_iou_off": round(float(iou[1:].max()), 4),
            "shape_symmetric": shape, "lpips_mesh_found": round(float(d[0]), 4),
            "lpips_mesh_true": round(float(d[1]), 4), "mesh_found_le_true": mesh_ok,
            "symmetric_found": shape and mesh_ok, "gt_iou_turned": round(iou_turned, 4),
            "gt_iou_off_worst": round(float(iou[1:].min()), 4),
            "turned_within_tolerance": turned_ok,
            "symmetric_found_loose": turned_ok and mesh_ok and abs(found[0] - el) <= TOLERANCE,
            "gt_iou_turn_min": round(float(iou_all_turns.min()), 4), "axis_symmetric": axis_ok,
            "symmetric_found_axis": axis_ok and mesh_ok and abs(found[0] - el) <= TOLERANCE}


@contextlib.contextmanager
def shared_across_elevations():
    """Compute the parts of the simulated backbone that do not depend on the input elevation
    (re-meshing, colour transfer and blur, geometry smoothing, the MV views) once per object:
    the same numbers, several times faster over four elevations. Keys hash the arguments' bytes."""
    def key(args):
        h = hashlib.sha1()
        for a in args:
            if isinstance(a, torch.Tensor):
                a = a.detach().cpu().numpy()
            if isinstance(a, np.ndarray):
                h.update(np.ascontiguousarray(a).tobytes())
            elif hasattr(a, "vertices") and hasattr(a, "faces"):  # a Mesh: its arrays
                for t in (a.vertices, a.faces, a.vertex_colors, a.uv, a.texture):
                    if t is not None:
                        h.update(t.detach().cpu().numpy().tobytes())
            elif dataclasses.is_dataclass(a) and hasattr(a, "input_elevation"):  # the settings, but for it
                h.update(repr(dataclasses.replace(a, input_elevation=0.0)).encode())
            elif not isinstance(a, (dict, np.random.Generator)):
                h.update(repr(a).encode())
        return h.hexdigest()

    def memo(fn, skip=()):
        store = {}

        @functools.wraps(fn)
        def wrapper(*args):
            k = key([a for i, a in enumerate(args) if i not in skip])
            if k not in store:
                store.clear()  # one object at a time
                store[k] = fn(*args)
            return store[k]
        return wrapper

    patches = [(defects, "winding_number_remesh", memo(defects.winding_number_remesh)),
               (defects, "transfer_colors", memo(defects.transfer_colors)),
               (defects, "smooth_geometry", memo(defects.smooth_geometry)),
               # the views' random streams are their own (defects.defect_rng), so reusing the result
               # leaves every other stream as it was; key: the GT, the cameras, the convention, the settings
               (simulated, "_simulated_views", memo(simulated._simulated_views, skip=(4, 5)))]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patches]
    for mod, name, fn in patches:
        setattr(mod, name, fn)
    try:
        yield
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)


def angle_error(a: float, b: float) -> float:
    """Absolute azimuth difference in degrees, wrapped to [0, 180]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("objects", nargs="?", help="comma-separated object folder names under $FANCY123_GSO_ROOT (shared/gso)")
    ap.add_argument("elevations", nargs="?", help="comma-separated backbone.input_elevation values (degrees)")
    ap.add_argument("metrics", nargs="?", help="comma-separated camera_search metrics")
    ap.add_argument("extra", nargs="?", default="{}", help="JSON of further CameraSearchConfig settings")
    ap.add_argument("--convention", default="instantmesh", help="backbone.convention of the simulated backbone")
    ap.add_argument("--azimuth", type=float, default=None, help="backbone.input_azimuth (default: the backbone's)")
    ap.add_argument("--backbone", default="{}", help="JSON of further simulated-backbone settings (a defect "
                                                     "switched off, e.g. '{\"mv_color_jitter\": 0}')")
    ap.add_argument("--rescore", metavar="JSONL", help="recompute the found-or-not checks of the rows of an earlier "
                                                       "run (its backbone runs again; no search) and print them")
    # a leading negative elevation ("-10,0,20,40") is a value, not an option
    args = ap.parse_args([" " + a if re.match(r"-\d", a) else a for a in sys.argv[1:]])
    torch.set_num_threads(1)
    root = Path(os.environ.get("FANCY123_GSO_ROOT", "shared/gso"))
    ctx = StageContext(renderer=default_renderer())
    extra = json.loads(args.extra)
    local = [LGM] if args.convention == "lgm" and "lgm" not in convention_names() else []
    with registered_conventions(*local), shared_across_elevations():
        if args.rescore:
            rescore(Path(args.rescore), root, ctx)
        else:
            run(args, root, ctx, get_convention(args.convention), extra, json.loads(args.backbone))


def rescore(path: Path, root: Path, ctx: StageContext) -> None:
    """The rows of an earlier run with :func:`equivalence` and :func:`axis_symmetry` recomputed at
    their found angles (absolute-azimuth rows only; others are printed as they are)."""
    for line in path.read_text().splitlines():
        row = json.loads(line)
        conv = get_convention(row["convention"])
        if conv.azimuth_absolute:
            bcfg = {"input_elevation": row["true"], "object": str(root / row["object"]), "convention": conv.name,
                    "input_azimuth": row["true_az"], **row.get("backbone", {})}
            res = simulated_backbone(bcfg, ctx)
            at = ((row["found"], row["az"]), (row["true"], row["true_az"]),
                  min(CameraSearchConfig().res, res.state.input_image.shape[0]))
            row.update(equivalence(res.ground_truth, res.state.input_image, conv, *at, ctx.renderer))
            row.update(axis_symmetry(res.ground_truth, res.state.mesh, res.state.input_image, conv, *at, ctx.renderer))
        print(json.dumps(row), flush=True)


def run(args, root: Path, ctx: StageContext, conv, extra: dict, backbone: dict) -> None:
    for name in args.objects.split(","):
        for el in (float(e) for e in args.elevations.split(",")):
            bcfg = {"input_elevation": el, "object": str(root / name), "convention": conv.name}
            if args.azimuth is not None:
                bcfg["input_azimuth"] = args.azimuth
            bcfg.update(backbone)
            res = simulated_backbone(bcfg, ctx)
            true_cam = res.eval_info["input_camera"]
            true_el, true_az = camera_elevation(true_cam), camera_azimuth(true_cam)
            # the MV fit does not depend on the metric: once per backbone run, then each metric's
            # search on the fitted copy (what search_camera does inside, without repeating the fit)
            base = CameraSearchConfig(**extra)
            fit = search_proxy(res.state.mesh, res.state.views, base, ctx.renderer)
            for m in args.metrics.split(","):
                cfg = CameraSearchConfig(metric=search_metric(m, fitted=base.mv_fit_steps > 0),
                                         **{**extra, "mv_fit_steps": 0, "mv_colors": False})
                t = time.time()
                # the views are passed for the tangency term; the fit and the colours are done above
                est = search_camera(fit.mesh, res.state.input_image, conv, cfg, ctx.renderer, res.state.views)
                row = {"object": name, "convention": conv.name, "true": round(true_el, 2), "metric": m,
                       "searched_with": est.metric,
                       "found": round(est.elevation, 2), "true_az": round(true_az, 2), "az": round(est.azimuth, 2),
                       "conf": round(est.confidence, 3), "iou": round(est.iou, 3),
                       "s": round(time.time() - t + fit.seconds, 2), "fit_s": round(fit.seconds, 2),
                       "mv_fit_steps": base.mv_fit_steps, "mv_fit_calibration": base.mv_fit_calibration,
                       "mv_colors": base.mv_colors, "epipolar_weight": base.epipolar_weight,
                       "outline_term": est.outline_term, "epipolar_floor": base.epipolar_floor,
                       "render_floor": render_floor(base, search_mode(base, conv)),
                       "term_confidence": term_confidence(base, search_mode(base, conv)),
                       "outline_px": None if est.outline_px is None else round(est.outline_px, 2),
                       "term_weights": None if est.term_weights is None else [round(w, 3) for w in est.term_weights],
                       "faces": res.state.mesh.num_faces, "runner_up": est.runner_up, "notes": est.notes}
                if backbone:
                    row["backbone"] = backbone
                if conv.azimuth_absolute:
                    row["az_err"] = round(angle_error(est.azimuth, true_az), 2)
                    at = ((est.elevation, est.azimuth), (true_el, true_az), min(cfg.res, res.state.input_image.shape[0]))
                    row.update(equivalence(res.ground_truth, res.state.input_image, conv, *at, ctx.renderer))
                    row.update(axis_symmetry(res.ground_truth, res.state.mesh, res.state.input_image, conv, *at,
                                             ctx.renderer))
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
