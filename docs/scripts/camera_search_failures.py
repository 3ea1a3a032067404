"""Pictures of camera-search cases (docs/fidelity.md, "Camera search"): one row per
(object, input elevation) with the input, the backbone's mesh at the true camera, the search's
copy (fitted to the MV silhouettes, coloured by the MV images) at the true camera, and that copy at
the found camera (the search at its defaults), each labelled.

    python docs/scripts/camera_search_failures.py OBJ:ELEV,OBJ:ELEV,... docs/img/OUT.png [lgm]

A third argument ``lgm`` uses LGM's camera layout (absolute azimuth, the input at the backbone's
``input_azimuth``), as ``camera_search_accuracy.py --convention lgm`` does.
"""
import os
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import convention_names, get_convention
from fancy123.enhancers.camera_search.config import CameraSearchConfig
from fancy123.enhancers.camera_search.search import WHITE, make_cameras, search_camera, search_metric, search_proxy
from fancy123.eval.protocol import camera_azimuth, camera_elevation
from fancy123.render import default_renderer, render_rgba
from fancy123.testing import registered_conventions

TILE, LABEL = 256, 18


def tile(rgb: torch.Tensor, text: str) -> np.ndarray:
    img = Image.fromarray((rgb.clamp(0, 1).cpu().numpy() * 255).astype(np.uint8)).resize((TILE, TILE), Image.LANCZOS)
    canvas = Image.new("RGB", (TILE, TILE + LABEL), "white")
    canvas.paste(img, (0, LABEL))
    ImageDraw.Draw(canvas).text((3, 3), text, fill=(0, 0, 0))
    return np.asarray(canvas)


def main() -> None:
    torch.set_num_threads(1)
    cases = [(c.rsplit(":", 1)[0], float(c.rsplit(":", 1)[1])) for c in sys.argv[1].split(",")]
    out = Path(sys.argv[2])
    root = Path(os.environ.get("FANCY123_GSO_ROOT", "shared/gso"))
    ctx = StageContext(renderer=default_renderer())
    name_conv = sys.argv[3] if len(sys.argv) > 3 else "instantmesh"
    local = []
    if name_conv == "lgm" and "lgm" not in convention_names():
        sys.path.insert(0, str(Path(__file__).parent))
        from camera_search_accuracy import LGM
        local = [LGM]
    with registered_conventions(*local):
        rows = make_rows(cases, root, ctx, get_convention(name_conv))
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, 0)).save(out)


def make_rows(cases, root: Path, ctx: StageContext, conv) -> list:
    cfg = CameraSearchConfig()
    rows = []
    for name, el in cases:
        res = simulated_backbone({"input_elevation": el, "object": str(root / name), "convention": conv.name}, ctx)
        true_el = round(camera_elevation(res.eval_info["input_camera"]), 6) + 0.0  # no "-0" in the labels
        true_az = camera_azimuth(res.eval_info["input_camera"])
        fit = search_proxy(res.state.mesh, res.state.views, cfg, ctx.renderer)  # what search_camera searches
        metric = search_metric(cfg.metric, fitted=True)
        est = search_camera(fit.mesh, res.state.input_image, conv,
                            CameraSearchConfig(metric=metric, mv_fit_steps=0, mv_colors=False), ctx.renderer,
                            res.state.views)  # the views for the epipolar tangency (fit and colours done above)
        cams = make_cameras(conv, [true_el, est.elevation], [true_az, est.azimuth], 1.0, None, 256)
        with torch.no_grad():
            initial = render_rgba(res.state.mesh, cams[0], background=WHITE, renderer=ctx.renderer)[0, ..., :3]
            fitted = render_rgba(fit.mesh, cams, background=WHITE, renderer=ctx.renderer)[..., :3]
        img = res.state.input_image
        inp = img[..., :3] * img[..., 3:] + (1 - img[..., 3:])
        rows.append(np.concatenate([
            tile(inp, f"{name[:24]} input, el {true_el:.0f} az {true_az:.0f}"),
            tile(initial, f"backbone mesh at el {true_el:.0f} az {true_az:.0f} (true)"),
            tile(fitted[0], f"search copy at el {true_el:.0f} az {true_az:.0f} (true)"),
            tile(fitted[1], f"search copy at {est.elevation:.0f}, {est.azimuth:.0f} (found, conf {est.confidence:.2f})"),
        ], 1))
        print(name, el, "found", est.elevation, est.azimuth, "confidence", round(est.confidence, 3), flush=True)
    return rows


if __name__ == "__main__":
    main()
