"""Quality of the ``appearance`` enhancer on GSO objects (simulated backbone, distort 0).

Per object: (a) oracle unwarped views + direct unprojection, (b) warped views + direct
unprojection (ghosting), (c) warped views + appearance, and the blurry initial mesh; 24-view
PSNR / SSIM / LPIPS-Alex (``fancy123.eval.protocol``) and ``mv_disagreement``. Closures:
``(X_c - X_b) / (X_a - X_b)`` for X = -mv_disagreement and PSNR.

    python benchmarks/appearance_quality.py --objects all --out appearance_quality.json \
        [--set w_normal=1 --set w_consensus=0.01] [--tag name]

Simulated states are cached under ``--cache`` (they take ~10 s each to build).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import fancy123  # noqa: F401  (first: sets the OpenMP wait policy before torch loads)
import torch
from omegaconf import OmegaConf

from fancy123 import paths
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.backbones import defects
from fancy123.backbones.simulated import DEFAULTS as SIM_DEFAULTS
from fancy123.enhancers.appearance import DEFAULTS, dense_field, enhance_appearance
from fancy123.enhancers.unproject import unproject_enhancer
from fancy123.eval.protocol import Evaluator, protocol_cameras
from fancy123.metrics.image import psnr, ssim
from fancy123.metrics.lpips import lpips_alex
from fancy123.render import render_rgba
from fancy123.state import State, Views

DEV_OBJECTS = ["My_First_Rolling_Lion", "Cole_Hardware_Mug_Classic_Blue", "Black_Elderberry_Syrup_54_oz_Gaia_Herbs",
               "Little_Big_Planet_3_Plush_Edition", "Threshold_Porcelain_Teapot_White",
               "Super_Mario_3D_World_Deluxe_Set", "Weisshai_Great_White_Shark", "JBL_Charge_Speaker_portable_wireless_wired_Green"]


def load_case(name: str, cache: Path, backbone: dict):
    key = "_".join(f"{k}{v}" for k, v in sorted(backbone.items()))
    f = cache / f"{name}_{key}.pt"
    if f.exists():
        return torch.load(f, weights_only=False)
    root = paths.gso_root()
    cfg = OmegaConf.create({"object": str(root / name), **backbone})
    out = simulated_backbone(cfg, StageContext(progress=False))
    case = {"state": out.state, "gt": out.ground_truth}
    cache.mkdir(parents=True, exist_ok=True)
    torch.save(case, f)
    return case


def residual_warp(fields: torch.Tensor, views: Views, seed: int) -> dict[str, float]:
    """RMS (px, over the views' foreground) of the simulated misalignment left after the
    fields: ``F(p) + d(p + F(p))`` (zero when the fields undo the warp ``d`` exactly), and of
    ``d`` itself. The simulator's fields are re-drawn from its seed (its first random draw)."""
    n, h, w, _ = views.images.shape
    d = defects.smooth_warp_fields(n, (h, w), SIM_DEFAULTS["mv_warp_px"], SIM_DEFAULTS["mv_warp_nodes"],
                                   torch.Generator().manual_seed(seed))
    f = dense_field(fields.cpu(), (h, w))
    d_at = defects.warp_images(d, f)  # d(p + F(p))
    fg = views.images[..., 3].cpu() > 0.5
    rms = lambda x: float(x.square().sum(-1)[fg].mean().sqrt())  # noqa: E731
    return {"after": rms(f + d_at), "before": rms(d)}


def copy_state(s: State, views: Views | None = None) -> State:
    return State(input_image=s.input_image, mesh=s.mesh.clone(), convention=s.convention,
                 views=views if views is not None else s.views, input_camera=s.input_camera)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default="dev", help="dev, all, or comma-separated names")
    ap.add_argument("--set", action="append", default=[], help="appearance key=value (repeatable)")
    ap.add_argument("--res", type=int, default=256, help="evaluation render size")
    ap.add_argument("--cache", default="/tmp/fancy123_appearance_cache")
    ap.add_argument("--out", default=None)
    ap.add_argument("--tag", default="")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.objects == "dev":
        names = DEV_OBJECTS
    elif args.objects == "all":
        names = sorted(p.name for p in paths.gso_root().iterdir() if p.is_dir())
    else:
        names = args.objects.split(",")
    overrides = {k: OmegaConf.create(f"v: {v}")["v"] for k, v in (s.split("=", 1) for s in args.set)}
    backbone = {"distort": 0.0, "seed": args.seed}
    metrics = {"psnr": psnr, "ssim": ssim, "lpips": lpips_alex}
    rows = []
    for name in names:
        case = load_case(name, Path(args.cache), backbone)
        st, gt = case["state"], case["gt"]
        conv = get_convention(st.convention)
        ev = Evaluator(gt, protocol_cameras(st.convention, args.res), st.input_image, None, metrics, geometry=False)
        ctx = StageContext(progress=False)
        oracle = Views(render_rgba(gt, st.views.cameras, background=conv.background).detach(), st.views.cameras)
        row = {"object": name, "faces": st.mesh.num_faces}
        ref = Path(args.cache) / f"{name}_seed{args.seed}_res{args.res}_refs.json"
        if ref.exists():
            row.update(json.loads(ref.read_text()))
        else:  # initial mesh, (a) and (b) do not depend on the appearance settings
            row["init"] = ev.score(st.mesh)[0]
            for tag, views in (("a", oracle), ("b", st.views)):
                s2 = unproject_enhancer(copy_state(st, views), None, ctx)
                row[tag] = {**ev.score(s2.mesh)[0], "mvd": s2.artifacts["mv_disagreement"]}
            ref.write_text(json.dumps({k: row[k] for k in ("init", "a", "b")}))
        t = time.perf_counter()
        mesh_c, result, mvd = enhance_appearance(st.mesh, st.views, {**DEFAULTS, **overrides})
        row["seconds"] = time.perf_counter() - t
        row["c"] = {**ev.score(mesh_c)[0], "mvd": mvd}
        row["residual_px"] = residual_warp(result.fields, st.views, backbone["seed"])
        a, b, c = row["a"], row["b"], row["c"]
        row["closure_mvd"] = (b["mvd"] - c["mvd"]) / (b["mvd"] - a["mvd"])
        row["closure_psnr"] = (c["psnr"] - b["psnr"]) / (a["psnr"] - b["psnr"])
        rows.append(row)
        print(f"{name[:28]:28s} F={row['faces']:6d} t={row['seconds']:.1f}s  mvd cl {row['closure_mvd']:.2f}  "
              f"psnr init {row['init']['psnr']:.2f} a {a['psnr']:.2f} b {b['psnr']:.2f} c {c['psnr']:.2f} "
              f"cl {row['closure_psnr']:.2f}  lpips init {row['init']['lpips']:.4f} b {b['lpips']:.4f} "
              f"c {c['lpips']:.4f}  ssim init {row['init']['ssim']:.4f} c {c['ssim']:.4f}  "
              f"residual {row['residual_px']['after']:.2f}/{row['residual_px']['before']:.2f} px", flush=True)
    mean = lambda f: sum(f(r) for r in rows) / len(rows)  # noqa: E731
    summary = {
        "objects": len(rows), "settings": overrides, "tag": args.tag,
        "closure_mvd": mean(lambda r: r["closure_mvd"]), "closure_psnr": mean(lambda r: r["closure_psnr"]),
        "min_closure_psnr": min(r["closure_psnr"] for r in rows),
        **{f"{k}_{m}": mean(lambda r, k=k, m=m: r[k][m]) for k in ("init", "a", "b", "c")
           for m in ("psnr", "ssim", "lpips")},
        "residual_px": mean(lambda r: r["residual_px"]["after"]),
        "warp_px": mean(lambda r: r["residual_px"]["before"]),
        "median_seconds": sorted(r["seconds"] for r in rows)[len(rows) // 2],
    }
    print(json.dumps(summary, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
