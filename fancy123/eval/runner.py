"""Run the configured backbone + enhancers over ground-truth objects and score every stage."""
from __future__ import annotations

import csv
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
from ..conventions import get_convention
from ..io.atomic import atomic_write
from ..pipeline import plan_run, run_pipeline
from ..registry import Registry, build_registry
from ..state import InputError
from . import cache
from ..io.rundir import _inside
from .config import DataConfig, EvalConfig
from .imported import (INPUTS_FILE, InputSet, MissingOutputs, align_ground_truth, is_import_backbone, read_picture,
                       sample_files)
from .protocol import Evaluator, camera_azimuth, camera_elevation, on_white, protocol_cameras

log = logging.getLogger(__name__)
EVAL_SECTIONS = ("eval", "data")  # the top-level keys fancy123-eval adds to the run config
# column order of the outputs; any other numeric key (a plugin metric, a stage diagnostic) follows
SUMMARY_KEYS = ("psnr", "ssim", "lpips", "lpips_vgg", "clip", "fid", "cd", "fscore", "normal_err",
                "input_iou", "input_psnr", "mv_disagreement")
NOT_AVERAGED = ("object", "stage", "seconds", "faces", "eval_seconds")
METRIC_KINDS = ("image", "geometry", "normal", "dataset")
FEATURES = "features.npz"  # per object: the dataset metrics' features, "<metric>/<stage>" and "<metric>/gt"
GRID_AZIMUTH = 135.0  # the grid's second view: this far round from the input, at the second elevation


def grid_views(protocol: EvalConfig) -> list[tuple[int, str]]:
    """(index into the protocol's views, label) of the grid's two views: the input view, and the
    one nearest GRID_AZIMUTH at the second elevation (the first when there is one); with the
    defaults views 0 and 11 (elevation 15, azimuth 135)."""
    n = protocol.num_azimuths
    e = min(1, len(protocol.elevations) - 1)
    a = round(GRID_AZIMUTH / 360.0 * n) % n
    el0, el1 = protocol.elevations[0], protocol.elevations[e]
    return [(0, f"el{el0:g} az0"), (e * n + a, f"el{el1:g} az{360.0 * a / n:g}")]
TILE = 128


def object_names(root: Path, names) -> list[str]:
    """``names`` if given (each must exist), else every GSO-layout folder under ``root``."""
    if not root.is_dir():
        raise InputError(f"data.root={root} is not a folder of GSO-layout objects")
    if names:
        names = list(dict.fromkeys(names))  # each object once
        missing = [n for n in names if not (root / n / "model.obj").exists()]
        if missing:
            raise InputError(f"data.root={root} has no object(s) {missing} (each needs <name>/model.obj)")
        return list(names)
    found = sorted(p.name for p in root.iterdir() if (p / "model.obj").exists())
    if not found:
        raise InputError(f"data.root={root} holds no <name>/model.obj folders")
    return found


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
        kind = getattr(registry.get("metric", m).obj, "kind", "image")
        if kind not in METRIC_KINDS:
            raise ConfigError(f"eval.metrics: metric {m!r} has kind {kind!r}; a metric's kind must be one of "
                              f"{', '.join(METRIC_KINDS)}")
    if not data.shard < data.num_shards:
        raise ConfigError(f"data.shard={data.shard}: must be < data.num_shards={data.num_shards}")
    if not protocol.elevations:
        raise ConfigError("eval.elevations=[]: give at least one elevation (the protocol's is [0,15,30])")
    return protocol, data


def metrics_by_kind(names: list[str], registry: Registry) -> dict[str, dict]:
    """``{kind: {name: metric}}`` for the metrics ``names`` (kind "image" when undeclared)."""
    out: dict[str, dict] = {k: {} for k in METRIC_KINDS}
    for m in names:
        fn = registry.get("metric", m).obj
        out[getattr(fn, "kind", "image")][m] = fn
    return out


def import_inputs(cfg: DictConfig, registry: Registry, data: DataConfig) -> InputSet | None:
    """For a backbone that imports a tool's outputs (:mod:`fancy123.eval.imported`), the input
    pictures its outputs were made from (``data.inputs``); None for a ground-truth backbone."""
    if not is_import_backbone(registry.get("backbone", cfg.backbone.name)):
        return None
    name = cfg.backbone.name
    outputs = cfg.backbone.get("outputs")
    if not outputs and not cfg.backbone.get("run"):
        raise ConfigError(f"backbone.outputs: set it to the folder backbone {name!r} wrote, one sample per object "
                          f"name, to evaluate its outputs (or backbone=simulated)")
    if outputs and not Path(outputs).is_dir():
        raise InputError(f"backbone.outputs={outputs}: folder not found")
    if not data.inputs:
        raise ConfigError(f"data.inputs: set it to the folder of input pictures `fancy123-eval inputs` wrote and "
                          f"backbone {name!r} was run on")
    inputs = InputSet.read(data.inputs)
    conv = cfg.backbone.get("convention")
    if isinstance(conv, str) and conv != inputs.convention:
        log.warning("data.inputs=%s were rendered in %s's input optics, backbone %r uses %s's", data.inputs,
                    inputs.convention, name, conv)
    return inputs


def _with_first_sample(cfg: DictConfig, registry: Registry) -> DictConfig:
    """``cfg`` with ``backbone.sample`` set to the first selected object for a backbone that
    imports outputs, so the check before any object sees what a sample provides (its views)."""
    try:
        if not is_import_backbone(registry.get("backbone", cfg.backbone.name)) or not cfg.data.root:
            return cfg
        names = object_names(Path(cfg.data.root), cfg.data.names)
    except Exception:  # check_settings reports what is wrong
        return cfg
    cfg = cfg.copy()
    OmegaConf.set_struct(cfg, False)
    cfg.backbone.sample = names[0]
    return cfg


def evaluate_object(cfg: DictConfig, name: str, obj_dir: Path, out_dir: Path,
                    protocol: EvalConfig | None = None, inputs: InputSet | None = None) -> list[dict]:
    """Rows (one per stage) of metrics for one object; writes ``row.png`` for the grid and,
    with dataset metrics, their features (``features.npz``).
    ``protocol``: the checked ``eval`` settings (None: checked here). ``inputs``: for a
    backbone's real outputs (:func:`import_inputs`), the pictures they were made from; the
    object's sample is ``backbone.sample=<name>``, its scan is loaded here (evaluation only)
    and MissingOutputs is raised when the sample cannot be imported."""
    cfg = cfg.copy()
    OmegaConf.set_struct(cfg, False)
    scan = None
    if inputs is None:
        cfg.backbone.object = str(obj_dir)
    else:
        from ..io.mesh import load_gso_object
        cfg.backbone.sample = name
        cfg.input = str(inputs.picture(name))
        if "input" in cfg.backbone:
            cfg.backbone.input = cfg.input
        scan = load_gso_object(obj_dir)  # the ground truth: only on_stage below reads it
    registry = build_registry()
    protocol = protocol or validate(cfg.get("eval"), EvalConfig, "eval")
    seed = int(cfg.get("seed", 0))
    kinds = metrics_by_kind(protocol.metrics, registry)
    views = [v for v, _ in grid_views(protocol)]  # the grid's two views, the same for every stage
    rows: list[dict] = []
    tiles: list[np.ndarray] = []
    features: dict[str, np.ndarray] = {}
    holder: dict = {}

    def on_stage(record, state, result):
        if "ev" not in holder:
            input_image = state.input_image
            if scan is not None:  # the scan moved into the backbone's frame from the backbone stage's state
                input_image = read_picture(inputs.picture(name), state.input_image.shape[0]).to(state.device)
                gt, cam, aligned = align_ground_truth(scan.to(state.device), state, inputs, protocol.align,
                                                      protocol.align_search, picture=input_image)
                eval_info = {"input_camera": cam, "input_background": None}  # the picture is straight alpha
            elif result.ground_truth is None:
                raise InputError(f"backbone {cfg.backbone.name!r} keeps no ground truth; evaluate with "
                                 f"backbone=simulated or a backbone's import mode (backbone.outputs=DIR)")
            else:
                gt, eval_info, aligned = result.ground_truth, result.eval_info, {}
            true_cam = eval_info.get("input_camera")
            cams = protocol_cameras(state.convention, protocol.res, tuple(protocol.elevations),
                                    protocol.num_azimuths, device=state.device,
                                    input_azimuth=0.0 if true_cam is None else camera_azimuth(true_cam))
            # a ground-truth backbone renders its input picture on the convention's background
            # (render_rgba); eval_info["input_background"] may say otherwise (None: straight alpha)
            background = eval_info.get("input_background", get_convention(state.convention).background)
            holder["ev"] = ev = Evaluator(gt, cams, input_image,
                                          eval_info.get("input_camera"), kinds["image"],
                                          geometry_metrics=kinds["geometry"], normal_metrics=kinds["normal"],
                                          dataset_metrics=kinds["dataset"], samples=protocol.samples, seed=seed,
                                          input_background=background)
            features.update({f"{m}/gt": f for m, f in ev.dataset_features(None).items()})
            tiles.append(_tile(on_white(input_image, background)))
            holder["truth"] = {} if true_cam is None else {  # the true input camera, for camera_search's columns
                "input_elevation_true": camera_elevation(true_cam), "input_azimuth_true": camera_azimuth(true_cam)}
            holder["truth"].update(aligned)
            tiles.extend(_tile(ev.gt_images[v]) for v in views)
        t0 = time.perf_counter()
        scores, renders = holder["ev"].score(record.mesh)
        features.update({f"{m}/{record.name}": f for m, f in holder["ev"].dataset_features(renders).items()})
        tiles.extend(_tile(renders[v, ..., :3]) for v in views)
        row = {"object": name, "stage": record.name, **scores, **record.info, **holder["truth"],
               "seconds": record.seconds, "faces": record.mesh.num_faces, "eval_seconds": time.perf_counter() - t0}
        rows.append(row)

    try:
        run_pipeline(cfg, out_dir if cfg.output.stages else None, registry=registry, on_stage=on_stage,
                     extra_sections=EVAL_SECTIONS)
    except InputError as exc:
        if inputs is not None and not rows:  # the sample (or its picture) is missing or cannot be imported
            raise MissingOutputs(str(exc)) from exc
        raise
    if features:
        with atomic_write(out_dir / FEATURES) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **features)
    with atomic_write(out_dir / "row.png") as tmp:
        Image.fromarray(np.concatenate(tiles, 1)).save(tmp, format="PNG")
    return rows


def _cached_rows(obj_out: Path, key: str, parts: dict, needs_features: bool) -> list[dict] | None:
    """The object's stored rows if they were computed under ``key`` (else None, logged why)."""
    done = obj_out / "result.json"
    if not done.exists():
        return None
    try:
        cached = json.loads(done.read_text())
    except (OSError, UnicodeDecodeError, ValueError):  # damaged (e.g. a disk filled mid-write): compute again
        log.info("%s: recomputing (its result.json cannot be read)", obj_out.name)
        return None
    if not isinstance(cached, dict) or "rows" not in cached:
        return None
    if cached.get("key") != key:
        log.info("%s: recomputing (changed: %s)", obj_out.name,
                 ", ".join(cache.changed_parts(cached.get("key_parts"), parts)))
        return None
    if not (obj_out / "row.png").exists() or (needs_features and not (obj_out / FEATURES).exists()):
        return None
    return cached["rows"]


def evaluate(cfg: DictConfig, run_dir: Path | str) -> dict:
    """Evaluate every selected object (reusing finished ones whose cache key matches, see
    :mod:`fancy123.eval.cache`), then write ``per_object.csv``, ``summary.json``,
    ``summary.md`` and ``grid.png``."""
    run_dir = Path(run_dir)
    registry = build_registry()
    protocol, data = check_settings(_with_first_sample(cfg, registry), registry)
    if not data.root:
        raise InputError("set data.root=DIR (a folder of GSO-layout objects, e.g. shared/gso)")
    root = Path(data.root)
    for key, folder in (("data.root", data.root), ("data.inputs", data.inputs)):
        if folder and _inside(run_dir.resolve(), Path(folder).resolve()):  # outputs among the inputs
            raise InputError(f"hydra.run.dir={run_dir}: lies inside {key}={folder}; choose a run directory outside it")
    names = object_names(root, data.names)[data.shard::data.num_shards]
    if not names:
        log.warning("data.shard=%d of data.num_shards=%d selects no object (fewer objects than shards); "
                    "the summary is empty", data.shard, data.num_shards)
    metrics = {m: registry.get("metric", m).obj for m in protocol.metrics}
    dataset = metrics_by_kind(protocol.metrics, registry)["dataset"]
    inputs = import_inputs(cfg, registry, data)  # a backbone's real outputs: the pictures they came from
    shared = cache.run_parts(cfg, registry, metrics)  # missing weight files stop here, before any object
    all_rows: list[dict] = []
    skipped: dict[str, str] = {}
    for name in tqdm(names, desc="objects", unit="obj", disable=not cfg.progress):
        obj_out = run_dir / "objects" / name
        parts = cache.key_parts(shared, name, root / name)
        if inputs is not None:  # the sample's files (none yet in run mode) and its input picture
            outputs = Path(cfg.backbone.get("outputs") or ".")
            files = sample_files(outputs, name) if cfg.backbone.get("outputs") else []
            parts["outputs"] = cache.outputs_digest(name, outputs, files, inputs.picture(name),
                                                    inputs.folder / INPUTS_FILE)
        key = cache.cache_key(parts)
        rows = _cached_rows(obj_out, key, parts, bool(dataset))
        if rows is None:
            try:
                rows = evaluate_object(cfg, name, root / name, obj_out, protocol, inputs)
            except MissingOutputs as exc:
                skipped[name] = str(exc)
                log.warning("%s: skipped (%s)", name, exc)
                continue
            with atomic_write(obj_out / "result.json") as tmp:
                tmp.write_text(json.dumps({"key": key, "key_parts": parts, "rows": rows}, indent=1))
            log.info("%s: %s", name, ", ".join(f"{r['stage']} psnr {r.get('psnr', float('nan')):.2f}" for r in rows))
        all_rows.extend(rows)
    names = [n for n in names if n not in skipped]
    if not names and skipped:
        first = next(iter(skipped.items()))
        raise InputError(f"backbone.outputs has no usable sample for any of the {len(skipped)} objects "
                         f"(first: {first[0]}: {first[1]})")
    set_scores = dataset_scores(dataset, [run_dir / "objects" / n / FEATURES for n in names])
    summary = summarise(all_rows, len(names), set_scores, metrics=protocol.metrics)
    if skipped:
        summary["skipped"] = skipped
    write_outputs(run_dir, all_rows, summary, [run_dir / "objects" / n / "row.png" for n in names],
                  [label for _, label in grid_views(protocol)])
    return summary


def dataset_scores(metrics: dict, feature_files: list[Path]) -> dict[str, dict[str, float]]:
    """``{stage: {metric: value}}`` of each dataset metric over the pooled features of all
    objects: a stage's features against the ground truth's of the objects that have the stage."""
    if not metrics:
        return {}
    pooled: dict[tuple[str, str], list] = {}
    for path in feature_files:
        with np.load(path) as f:
            stored = {k: f[k] for k in f.files}
        for key, feats in stored.items():
            metric, stage = key.split("/", 1)
            if metric in metrics and stage != "gt":
                pooled.setdefault((metric, stage), []).append((feats, stored[f"{metric}/gt"]))
    out: dict[str, dict[str, float]] = {}
    for (metric, stage), pairs in pooled.items():
        pred = np.concatenate([p for p, _ in pairs])
        target = np.concatenate([t for _, t in pairs])
        out.setdefault(stage, {})[metric] = float(metrics[metric].from_features(pred, target))
    return out


def _averaged_keys(rows: list[dict]) -> list[str]:
    """Keys with numeric values, known metrics first (SUMMARY_KEYS order), then the rest sorted."""
    found = {k for r in rows for k, v in r.items()
             if k not in NOT_AVERAGED and isinstance(v, (int, float)) and not isinstance(v, bool)}
    return [k for k in SUMMARY_KEYS if k in found] + sorted(found - set(SUMMARY_KEYS))


def summarise(rows: list[dict], n_objects: int, dataset: dict[str, dict[str, float]] | None = None,
              metrics: list[str] | None = None) -> dict:
    """``{"objects": N, "stages": {stage: {key: mean, "seconds": median, "faces": mean}}}``:
    the mean over objects of every numeric key of the rows (metrics and stage diagnostics;
    non-finite values left out), plus ``dataset`` (``{stage: {metric: value}}``, statistics of
    the whole set such as FID). ``metrics``: the evaluated metric names, recorded for the table."""
    stages: dict[str, dict] = {}
    keys = _averaged_keys(rows)
    for stage in dict.fromkeys(r["stage"] for r in rows):
        rs = [r for r in rows if r["stage"] == stage]
        entry = {}
        for k in keys:
            vals = [r[k] for r in rs if isinstance(r.get(k), (int, float)) and np.isfinite(r[k])]
            if vals:
                entry[k] = float(np.mean(vals))
        entry.update((dataset or {}).get(stage, {}))
        entry["seconds"] = float(statistics.median(r["seconds"] for r in rs))
        entry["faces"] = float(np.mean([r["faces"] for r in rs]))
        stages[stage] = entry
    out = {"objects": n_objects, "stages": stages}
    if metrics is not None:
        out["metrics"] = list(metrics)
    return out


def write_outputs(run_dir: Path, rows: list[dict], summary: dict, row_images: list[Path],
                  views: list[str] = ("el0 az0", "el15 az135")) -> None:
    keys = ["object", "stage"] + [k for k in SUMMARY_KEYS if any(k in r for r in rows)] + ["seconds", "faces"]
    extra = sorted({k for r in rows for k in r} - set(keys) - {"eval_seconds"})  # diagnostics, plugin metrics
    with atomic_write(run_dir / "per_object.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys + extra, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    with atomic_write(run_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    with atomic_write(run_dir / "summary.md") as tmp:
        tmp.write_text(summary_markdown(summary))
    stages = list(dict.fromkeys(r["stage"] for r in rows))
    labels = ["input"] + [f"GT {v}" for v in views] + [f"{s} {v}" for s in stages for v in views]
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
    """The metrics of ``summary`` as a table (stage diagnostics stay in summary.json)."""
    shown = list(SUMMARY_KEYS) + [m for m in summary.get("metrics", []) if m not in SUMMARY_KEYS]
    cols = [k for k in shown if any(k in s for s in summary["stages"].values())] + ["seconds", "faces"]
    lines = [f"Objects: {summary['objects']}. Means over objects; seconds = median stage time.", "",
             *([f"Skipped (no usable backbone outputs): {', '.join(summary['skipped'])}.", ""]
               if summary.get("skipped") else []),
             "| stage | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for stage, s in summary["stages"].items():
        cells = []
        for c in cols:
            v = s.get(c)
            cells.append("" if v is None else (f"{v:.0f}" if c == "faces" else f"{v:.4f}" if abs(v) < 10 else f"{v:.2f}"))
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
