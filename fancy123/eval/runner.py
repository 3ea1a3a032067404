"""Run the configured backbone + enhancers over ground-truth objects and score every stage."""
from __future__ import annotations

import csv
import hashlib
import json
import logging
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from PIL import Image
from tqdm import tqdm

from ..config import ConfigError, validate
from ..io.atomic import atomic_write
from ..pipeline import plan_run, run_pipeline
from ..registry import Registry, build_registry
from ..state import InputError
from .config import DataConfig, EvalConfig
from .protocol import Evaluator, composite_white, protocol_cameras

log = logging.getLogger(__name__)
EVAL_SECTIONS = ("eval", "data")  # the top-level keys fancy123-eval adds to the run config
SUMMARY_KEYS = ("psnr", "ssim", "lpips", "cd", "fscore", "input_iou", "input_psnr", "mv_disagreement")
GRID_VIEWS = (0, 11)  # (elevation 0, azimuth 0) and (elevation 15, azimuth 135) of the 24 views
TILE = 128


def object_names(root: Path, names) -> list[str]:
    """``names`` if given (each must exist), else every GSO-layout folder under ``root``."""
    if not root.is_dir():
        raise InputError(f"data.root={root} is not a folder of GSO-layout objects")
    if names:
        missing = [n for n in names if not (root / n / "model.obj").exists()]
        if missing:
            raise InputError(f"data.root={root} has no object(s) {missing} (each needs <name>/model.obj)")
        return list(names)
    found = sorted(p.name for p in root.iterdir() if (p / "model.obj").exists())
    if not found:
        raise InputError(f"data.root={root} holds no <name>/model.obj folders")
    return found


def config_hash(cfg: DictConfig, name: str) -> str:
    """Hash of everything that affects one object's result (not data selection, not hydra)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    for k in ("data", "hydra", "progress"):
        c.pop(k, None)
    return hashlib.sha1(json.dumps([c, name], sort_keys=True, default=str).encode()).hexdigest()[:16]


def _tile(img: torch.Tensor) -> np.ndarray:
    t = torch.nn.functional.interpolate(img.permute(2, 0, 1)[None].float(), size=(TILE, TILE), mode="area")
    return (t[0].permute(1, 2, 0).clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)


def check_settings(cfg: DictConfig, registry: Registry) -> tuple[EvalConfig, DataConfig]:
    """Check the whole config before any object runs: the run's settings and components
    (:func:`fancy123.pipeline.plan_run`), ``eval`` and ``data``; ConfigError names the key."""
    plan_run(cfg, registry, EVAL_SECTIONS)
    protocol = validate(cfg.get("eval"), EvalConfig, "eval")
    data = validate(cfg.get("data"), DataConfig, "data")
    known = registry.names("metric")
    for m in protocol.metrics:
        if m not in known:
            raise ConfigError(f"eval.metrics: unknown metric {m!r}; registered: {', '.join(known)}")
    if not data.shard < data.num_shards:
        raise ConfigError(f"data.shard={data.shard}: must be < data.num_shards={data.num_shards}")
    return protocol, data


def evaluate_object(cfg: DictConfig, name: str, obj_dir: Path, out_dir: Path,
                    protocol: EvalConfig | None = None) -> list[dict]:
    """Rows (one per stage) of metrics for one object; writes ``row.png`` for the grid.
    ``protocol``: the checked ``eval`` settings (None: checked here)."""
    cfg = cfg.copy()
    OmegaConf.set_struct(cfg, False)
    cfg.backbone.object = str(obj_dir)
    registry = build_registry()
    protocol = protocol or validate(cfg.get("eval"), EvalConfig, "eval")
    seed = int(cfg.get("seed", 0))
    image_metrics = {}
    geometry = False
    for m in protocol.metrics:
        comp = registry.get("metric", m)
        if getattr(comp.obj, "kind", "image") == "geometry":
            geometry = True
        else:
            image_metrics[m] = comp.obj
    rows: list[dict] = []
    tiles: list[np.ndarray] = []
    holder: dict = {}

    def on_stage(record, state, result):
        if result.ground_truth is None:
            raise InputError(f"backbone {cfg.backbone.name!r} keeps no ground truth; evaluate with backbone=simulated")
        if "ev" not in holder:
            cams = protocol_cameras(state.convention, protocol.res, tuple(protocol.elevations),
                                    protocol.num_azimuths, device=state.device)
            holder["ev"] = ev = Evaluator(result.ground_truth, cams, state.input_image,
                                          result.eval_info.get("input_camera"), image_metrics, geometry,
                                          samples=protocol.samples, seed=seed)
            inp = state.input_image
            tiles.append(_tile(composite_white(inp)))
            tiles.extend(_tile(composite_white(ev.gt_renders[v])) for v in GRID_VIEWS)
        t0 = time.perf_counter()
        scores, renders = holder["ev"].score(record.mesh)
        tiles.extend(_tile(composite_white(renders[v])) for v in GRID_VIEWS)
        row = {"object": name, "stage": record.name, **scores, **record.info,
               "seconds": record.seconds, "faces": record.mesh.num_faces, "eval_seconds": time.perf_counter() - t0}
        rows.append(row)

    run_pipeline(cfg, out_dir if cfg.output.stages else None, registry=registry, on_stage=on_stage,
                 extra_sections=EVAL_SECTIONS)
    with atomic_write(out_dir / "row.png") as tmp:
        Image.fromarray(np.concatenate(tiles, 1)).save(tmp, format="PNG")
    return rows


def evaluate(cfg: DictConfig, run_dir: Path | str) -> dict:
    """Evaluate every selected object (resuming finished ones whose config hash matches),
    then write ``per_object.csv``, ``summary.json``, ``summary.md`` and ``grid.png``."""
    run_dir = Path(run_dir)
    protocol, data = check_settings(cfg, build_registry())
    if not data.root:
        raise InputError("set data.root=DIR (a folder of GSO-layout objects, e.g. shared/gso)")
    root = Path(data.root)
    names = object_names(root, data.names)[data.shard::data.num_shards]
    all_rows: list[dict] = []
    for name in tqdm(names, desc="objects", unit="obj", disable=not cfg.progress):
        obj_out = run_dir / "objects" / name
        done = obj_out / "result.json"
        h = config_hash(cfg, name)
        if done.exists():
            cached = json.loads(done.read_text())
            if cached.get("config_hash") == h and (obj_out / "row.png").exists():
                all_rows.extend(cached["rows"])
                continue
        rows = evaluate_object(cfg, name, root / name, obj_out, protocol)
        with atomic_write(done) as tmp:
            tmp.write_text(json.dumps({"config_hash": h, "rows": rows}, indent=1))
        all_rows.extend(rows)
        log.info("%s: %s", name, ", ".join(f"{r['stage']} psnr {r.get('psnr', float('nan')):.2f}" for r in rows))
    summary = summarise(all_rows, len(names))
    write_outputs(run_dir, all_rows, summary, [run_dir / "objects" / n / "row.png" for n in names])
    return summary


def summarise(rows: list[dict], n_objects: int) -> dict:
    """``{"objects": N, "stages": {stage: {metric: mean, "seconds": median, "faces": mean}}}``."""
    stages: dict[str, dict] = {}
    for stage in dict.fromkeys(r["stage"] for r in rows):
        rs = [r for r in rows if r["stage"] == stage]
        entry = {}
        for k in SUMMARY_KEYS:
            vals = [r[k] for r in rs if k in r and r[k] is not None and np.isfinite(r[k])]
            if vals:
                entry[k] = float(np.mean(vals))
        entry["seconds"] = float(statistics.median(r["seconds"] for r in rs))
        entry["faces"] = float(np.mean([r["faces"] for r in rs]))
        stages[stage] = entry
    return {"objects": n_objects, "stages": stages}


def write_outputs(run_dir: Path, rows: list[dict], summary: dict, row_images: list[Path]) -> None:
    keys = ["object", "stage"] + [k for k in SUMMARY_KEYS if any(k in r for r in rows)] + ["seconds", "faces"]
    extra = sorted({k for r in rows for k in r} - set(keys) - {"eval_seconds"})
    with atomic_write(run_dir / "per_object.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys + extra, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    with atomic_write(run_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    with atomic_write(run_dir / "summary.md") as tmp:
        tmp.write_text(summary_markdown(summary))
    stages = list(dict.fromkeys(r["stage"] for r in rows))
    labels = ["input", "GT el0 az0", "GT el15 az135"] + [f"{s} {v}" for s in stages for v in ("el0 az0", "el15 az135")]
    grid = grid_image([p for p in row_images if p.exists()], labels)
    if grid is not None:
        with atomic_write(run_dir / "grid.png") as tmp:
            grid.save(tmp, format="PNG")


def grid_image(row_images: list[Path], labels: list[str]) -> Image.Image | None:
    """Stack per-object rows under a header of column labels; each row is named by its object."""
    from PIL import ImageDraw

    if not row_images:
        return None
    rows = [np.asarray(Image.open(p).convert("RGB")) for p in row_images]
    width = max(TILE * len(labels), max(r.shape[1] for r in rows))
    header = 16
    canvas = Image.new("RGB", (width, header + sum(r.shape[0] for r in rows)), "white")
    draw = ImageDraw.Draw(canvas)
    for i, label in enumerate(labels):
        draw.text((i * TILE + 3, 3), label, fill=(0, 0, 0))
    y = header
    for path, r in zip(row_images, rows):
        canvas.paste(Image.fromarray(r), (0, y))
        draw.text((3, y + 2), path.parent.name[:20], fill=(60, 60, 60))
        y += r.shape[0]
    return canvas


def summary_markdown(summary: dict) -> str:
    cols = [k for k in SUMMARY_KEYS if any(k in s for s in summary["stages"].values())] + ["seconds", "faces"]
    lines = [f"Objects: {summary['objects']}. Means over objects; seconds = median stage time.", "",
             "| stage | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for stage, s in summary["stages"].items():
        cells = []
        for c in cols:
            v = s.get(c)
            cells.append("" if v is None else (f"{v:.0f}" if c == "faces" else f"{v:.4f}" if abs(v) < 10 else f"{v:.2f}"))
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
