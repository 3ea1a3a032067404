"""``comparison.png`` of a multirun: every job's final stage side by side, labelled by the
settings the sweep changed.

``fancy123 -m enhancers.appearance.grid=10,20,40`` writes one run directory per job; when the
sweep ends, :class:`SweepComparison` (a Hydra callback, listed in ``conf/config.yaml``) takes
from each job's ``report.png`` its last column (the final mesh from the input view, a side view,
the zoom, the overlay and the difference with the input) and puts them beside the input, under
each job's swept values, in ``<sweep dir>/comparison.png``. When the jobs' inputs differ, each
job's input column comes before its result. Jobs without a report (``output.report=false``, a
failed job, ``fancy123-eval``) are left out; a comparison that cannot be made is logged, and
never fails the sweep.
"""
from __future__ import annotations

import logging
import textwrap
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

log = logging.getLogger(__name__)

LABEL_LINE = 14  # pixels per label line
LABEL_LINES = 3


def job_dirs(sweep_dir: Path, since: float | None = None) -> list[Path]:
    """The job folders of a sweep that hold a report, by job number (Hydra's ``subdir``);
    ``since``: only reports written at or after this time (``time.time()``), so that a sweep
    into a reused folder leaves out the jobs of an earlier one."""
    found = [p.parent for p in Path(sweep_dir).glob("*/report.png") if since is None or p.stat().st_mtime >= since]
    return sorted(found, key=lambda p: (not p.name.isdigit(), int(p.name) if p.name.isdigit() else 0, p.name))


def job_overrides(job: Path) -> list[str]:
    """The job's command-line overrides (``.hydra/overrides.yaml``; [] when absent)."""
    from omegaconf import OmegaConf

    path = job / ".hydra" / "overrides.yaml"
    if not path.exists():
        return []
    return [str(o) for o in OmegaConf.load(path)]


def swept_labels(overrides: list[list[str]]) -> list[str]:
    """Per job, the overrides that differ between the jobs (all of them for a single job), or the
    job's folder name where none differ."""
    common = set.intersection(*(set(o) for o in overrides)) if len(overrides) > 1 else set()
    return [" ".join(o for o in job if o not in common) for job in overrides]


def _columns(image: Image.Image, layout: dict) -> tuple[np.ndarray, np.ndarray]:
    """(input column, last column) of a report, tiles only (no label rows; the input column keeps
    the row names drawn on it), as (H, res, 3) uint8."""
    res, top = int(layout["res"]), int(layout["top"])
    arr = np.asarray(image.convert("RGB"))
    body = arr[top: top + len(layout["rows"]) * res]
    last = len(layout["columns"]) - 1
    return body[:, :res], body[:, last * res:(last + 1) * res]


def make_comparison(jobs: list[Path]) -> Image.Image:
    """The comparison image of the jobs' reports (see the module docstring).

    Raises ValueError when no job has a report with a stored layout, or the reports' tile sizes
    or rows differ (``output.report_res`` swept, or a geometry stage in some jobs only)."""
    from .report import report_layout

    reports = []
    for job in jobs:
        with Image.open(job / "report.png") as im:
            im.load()
            layout = report_layout(im)
            if layout is None:
                log.warning("comparison: %s has no layout (written by another version); left out", job / "report.png")
                continue
            reports.append((job, layout, *_columns(im, layout)))
    if not reports:
        raise ValueError("no job has a report.png with its layout")
    shapes = {(r[1]["res"], tuple(r[1]["rows"])) for r in reports}
    if len(shapes) > 1:
        raise ValueError("the jobs' reports differ in tile size or rows (output.report_res or the stages swept)")
    res, rows = reports[0][1]["res"], reports[0][1]["rows"]
    labels = swept_labels([job_overrides(r[0]) for r in reports])
    same_input = all(np.array_equal(r[2], reports[0][2]) for r in reports)
    columns = [("input image", reports[0][2])] if same_input else []
    for (job, layout, inp, last), label in zip(reports, labels):
        label = label or job.name
        if not same_input:
            columns.append((f"input: {label}", inp))
        columns.append((f"{layout['columns'][-1]}: {label}", last))
    top = LABEL_LINE * LABEL_LINES + 8
    canvas = Image.new("RGB", (res * len(columns), top + len(rows) * res), "white")
    draw = ImageDraw.Draw(canvas)
    width = max(8, res // 6)  # characters per line of the default font
    for c, (label, tiles) in enumerate(columns):
        lines = textwrap.wrap(label, width)[:LABEL_LINES] or [""]
        for i, line in enumerate(lines):
            draw.text((c * res + 4, 4 + i * LABEL_LINE), line, fill=(0, 0, 0))
        canvas.paste(Image.fromarray(np.ascontiguousarray(tiles)), (c * res, top))
    return canvas  # the row names come with the input column, as the reports drew them


def write_comparison(sweep_dir: Path, since: float | None = None) -> Path | None:
    """Write ``comparison.png`` into ``sweep_dir`` from its jobs' reports (written ``since``, see
    :func:`job_dirs`); its path, or None when no job has a report."""
    from .io.atomic import atomic_write

    jobs = job_dirs(sweep_dir, since)
    if not jobs:
        return None
    image = make_comparison(jobs)
    path = Path(sweep_dir) / "comparison.png"
    with atomic_write(path) as tmp:
        image.save(tmp, format="PNG")
    return path


try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - Hydra without callbacks
    Callback = object


class SweepComparison(Callback):
    """Hydra callback: :func:`write_comparison` of this sweep's jobs when a multirun ends."""

    started: float | None = None

    def on_multirun_start(self, config, **kwargs) -> None:
        self.started = time.time() - 1.0  # file times may be rounded down to the second

    def on_multirun_end(self, config, **kwargs) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        try:
            path = write_comparison(sweep_dir, self.started)
        except Exception as exc:  # the jobs' own outputs are written; a comparison is a bonus
            log.warning("comparison.png not written (%s: %s)", type(exc).__name__, exc)
            return
        if path is not None:
            log.info("comparison of %d jobs: %s", len(job_dirs(sweep_dir, self.started)), path)
