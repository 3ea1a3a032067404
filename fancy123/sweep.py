"""``comparison.png`` of a multirun: every job's final stage side by side, labelled by the
settings the sweep changed.

``fancy123 -m enhancers.appearance.grid=10,20,40`` writes one run directory per job. After each
job, :class:`SweepComparison` (a Hydra callback, listed in ``conf/config.yaml``) takes from the
``report.png`` of every job of this sweep so far its last column (the final mesh from the input
view, a side view, the zoom, the overlay and the difference with the input) and puts them beside
the input, under each job's swept values and found camera, in ``<sweep dir>/comparison.png``;
so a sweep stopped by a failing job still has the comparison of the jobs before it. When the
jobs' inputs differ, each job's input column comes before its result. Jobs without a report
(``output.report=false``, ``fancy123-eval``) are left out. A comparison that cannot be made is
logged and never fails the sweep; the previous sweep's comparison in a reused folder is removed
when the sweep starts, and a ``comparison.png`` the project did not write is never replaced.
"""
from __future__ import annotations

import logging
import textwrap
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont, PngImagePlugin

log = logging.getLogger(__name__)

NAME = "comparison.png"
MARKER = "fancy123-comparison"  # PNG text chunk: this file is ours to replace
LABEL_LINE = 15  # pixels per label line
SINCE_SLACK = 1.0  # seconds: file times may be rounded down to the second


def sweep_started(sweep_dir: Path) -> float | None:
    """When this sweep started: the time of its ``multirun.yaml`` (Hydra writes it first), less
    :data:`SINCE_SLACK`; None without one."""
    path = Path(sweep_dir) / "multirun.yaml"
    return path.stat().st_mtime - SINCE_SLACK if path.exists() else None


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


def swept_labels(overrides: list[list[str]]) -> list[list[str]]:
    """Per job, the overrides that differ between the jobs (all of them for a single job)."""
    common = set.intersection(*(set(o) for o in overrides)) if len(overrides) > 1 else set()
    return [[o for o in job if o not in common] for job in overrides]


def _font():
    """A label font whose dots show (Pillow's scalable default where FreeType is there)."""
    try:
        return ImageFont.load_default(size=13)
    except (TypeError, ImportError, OSError):  # Pillow < 10.1 or no FreeType: the bitmap font
        return ImageFont.load_default()


def _wrap(parts: list[str], width: int) -> list[str]:
    """Label lines: each part on lines of its own, broken at spaces, or anywhere when one word
    is wider than ``width`` characters."""
    return [line for part in parts for line in (textwrap.wrap(part, width, break_on_hyphens=False) or [""])]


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
    swept = swept_labels([job_overrides(r[0]) for r in reports])
    same_input = all(np.array_equal(r[2], reports[0][2]) for r in reports)
    width = max(8, res // 7)  # characters per line of the label font
    columns = [(_wrap(["input image"], width), reports[0][2])] if same_input else []
    for (job, layout, inp, last), values in zip(reports, swept):
        values = values or [f"job {job.name}"]
        if not same_input:
            columns.append((_wrap(["input of:", *values], width), inp))
        parts = [layout["columns"][-1], *values] + ([layout["camera"]] if layout.get("camera") else [])
        columns.append((_wrap(parts, width), last))
    top = LABEL_LINE * max(len(lines) for lines, _ in columns) + 8
    canvas = Image.new("RGB", (res * len(columns), top + len(rows) * res), "white")
    draw, font = ImageDraw.Draw(canvas), _font()
    for c, (lines, tiles) in enumerate(columns):
        for i, line in enumerate(lines):
            draw.text((c * res + 4, 4 + i * LABEL_LINE), line, fill=(0, 0, 0), font=font)
        canvas.paste(Image.fromarray(np.ascontiguousarray(tiles)), (c * res, top))
    return canvas  # the row names come with the input column, as the reports drew them


def _ours(path: Path) -> bool:
    """Whether ``path`` is a comparison this module wrote (its marker chunk)."""
    try:
        with Image.open(path) as im:
            return MARKER in im.info
    except OSError:
        return False


def write_comparison(sweep_dir: Path, since: float | None = None) -> Path | None:
    """Write ``comparison.png`` into ``sweep_dir`` from its jobs' reports (written ``since``, see
    :func:`job_dirs`); its path, or None when no job has a report.

    Raises ValueError when the jobs cannot be compared, or a ``comparison.png`` that this
    module did not write is in the way."""
    from .io.atomic import atomic_write

    jobs = job_dirs(sweep_dir, since)
    if not jobs:
        return None
    path = Path(sweep_dir) / NAME
    if path.exists() and not _ours(path):
        raise ValueError(f"{path} was not written by fancy123; move it to get the sweep's comparison")
    image = make_comparison(jobs)
    info = PngImagePlugin.PngInfo()
    info.add_text(MARKER, str(len(jobs)))
    with atomic_write(path) as tmp:
        image.save(tmp, format="PNG", pnginfo=info)
    return path


try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - Hydra without callbacks
    Callback = object


def _is_multirun(config) -> bool:
    mode = config.hydra.get("mode") if "hydra" in config else None
    return mode is not None and str(mode).endswith("MULTIRUN")


class SweepComparison(Callback):
    """Hydra callback: a sweep's ``comparison.png``, rewritten after each job and at the end."""

    def on_multirun_start(self, config, **kwargs) -> None:
        stale = Path(str(config.hydra.sweep.dir)) / NAME
        if stale.exists() and _ours(stale):
            stale.unlink()
            log.info("removed the previous sweep's %s", stale)

    def on_job_end(self, config, job_return=None, **kwargs) -> None:
        if _is_multirun(config):
            self._write(config, quiet=True)

    def on_multirun_end(self, config, **kwargs) -> None:
        self._write(config, quiet=False)

    def _write(self, config, quiet: bool) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        since = sweep_started(sweep_dir)
        try:
            path = write_comparison(sweep_dir, since)
        except Exception as exc:  # the jobs' own outputs are written; a comparison is a bonus
            if not quiet:
                log.warning("%s not written (%s: %s)", sweep_dir / NAME, type(exc).__name__, exc)
            return
        if quiet:
            return
        if path is None:
            if "eval" not in config:  # fancy123-eval's jobs write no report by design
                log.info("no job of the sweep wrote a report.png (output.report=false?): no %s", NAME)
        else:
            log.info("comparison of %d jobs: %s", len(job_dirs(sweep_dir, since)), path)
