"""The run directory: checked before the backbone runs, cleaned of the previous run's outputs,
and a manifest of what this run wrote.

* :meth:`RunDir.check` (nothing changes on disk but a probe file): the directory is creatable
  and writable, it holds no input and lies inside no input folder (a backbone's output folder
  counts, whether it exists yet or not), no input lies where this run writes (``mesh.glb``,
  ``report.png``, ``turntable.gif``, ``stages/...``) or among the previous run's outputs, and no directory sits
  where a file goes (or a file where ``stages/`` goes).
* :meth:`RunDir.prepare`: removes the temporary ``*.part`` files of interrupted writes and every
  file the previous run's ``manifest.json`` lists. Files the project did not write, and
  ``fancy123-eval``'s per-object cache, are never listed, so they stay.
* While :meth:`RunDir.recording` is active, every :func:`fancy123.io.atomic.atomic_write` under
  the directory is added to the manifest (rewritten after each file, so even a killed run leaves
  a manifest of what it wrote) and refused when it would replace an input.
* :meth:`RunDir.discard`: a run that does not finish (an error, Ctrl-C) removes what it wrote.
"""
from __future__ import annotations

import contextlib
import contextvars
import json
import logging
import os
import tempfile
from pathlib import Path

from ..errors import InputError

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
# Files of the run directory that are not listed in the manifest but belong to every run.
RUN_FILES = ("mesh.glb", "report.png", "turntable.gif", "config.resolved.yaml", MANIFEST)
STAGES = "stages"
PART_SUFFIX = ".part"  # atomic_write's temporary files: .<stem>.<random><suffix>.part

_active: contextvars.ContextVar["RunDir | None"] = contextvars.ContextVar("fancy123_run_dir", default=None)


def active() -> "RunDir | None":
    """The run directory whose writes are being recorded, if any."""
    return _active.get()


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


class RunDir:
    """The run directory ``path`` of a run reading ``inputs`` (paths of files or folders) and
    ``folders`` (folders a backbone reads, or in run mode writes, which may not exist yet)."""

    def __init__(self, path: str | os.PathLike, inputs: tuple[str, ...] = (), key: str = "hydra.run.dir",
                 folders: tuple[str, ...] = ()):
        self.path = Path(path).resolve()
        self.inputs = tuple(Path(p).resolve() for p in inputs)
        self.folders = tuple(Path(p).resolve() for p in folders)
        self.key = key
        self.written: list[str] = []

    # -- before the backbone -------------------------------------------------------------
    def previous_outputs(self) -> list[Path]:
        """The files the previous run's manifest lists (only paths inside this directory)."""
        manifest = self.path / MANIFEST
        if not manifest.is_file():
            return []
        try:
            listed = json.loads(manifest.read_text(encoding="utf-8")).get("outputs", [])
        except (OSError, ValueError, AttributeError):
            log.warning("%s: unreadable manifest; the previous run's outputs are left as they are", manifest)
            return []
        out = []
        for rel in listed:
            p = (self.path / str(rel)).resolve()
            if _inside(p, self.path) and p != self.path:
                out.append(p)
        return out

    def _is_output_path(self, p: Path) -> bool:
        if p.parent == self.path and p.name in RUN_FILES:
            return True
        return _inside(p, self.path / STAGES)

    def check(self) -> None:
        """Raise InputError (one line naming the path and the fix) when the run could not write
        its outputs, or would replace or delete one of its inputs."""
        self.check_inputs()
        where = f"{self.key}={self.path}"
        stages = self.path / STAGES
        if stages.exists() and not stages.is_dir():
            raise InputError(f"{stages}: is a file where the run writes its stage meshes; move it or choose "
                             f"another {self.key}")
        for name in RUN_FILES:
            if (self.path / name).is_dir():
                raise InputError(f"{self.path / name}: is a directory where the run writes a file; move it or "
                                 f"choose another {self.key}")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".fancy123-probe.", dir=self.path)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise InputError(f"{where}: cannot write there ({exc.strerror or exc}); choose another {self.key}") from None

    def check_inputs(self) -> None:
        """The part of :meth:`check` about the inputs, which writes nothing (the CLI runs it before
        Hydra writes ``.hydra/``): InputError when the directory is a file, would write over an
        input, holds one, or lies in an input folder."""
        where = f"{self.key}={self.path}"
        if self.path.exists() and not self.path.is_dir():
            raise InputError(f"{where}: is a file, not a directory; choose another {self.key}")
        previous = set(self.previous_outputs())
        for inp in self.inputs:
            if self._is_output_path(inp) or inp in previous:
                raise InputError(f"{inp}: is an input and an output of this run directory (refusing to overwrite "
                                 f"an input file); copy it elsewhere or choose another {self.key}")
        for inp in self.inputs + self.folders:
            if inp in self.folders or inp.is_dir():
                if _inside(self.path, inp):
                    raise InputError(f"{where}: is an input folder ({inp}) or inside one; choose another {self.key}")
            if _inside(inp, self.path):  # outputs and Hydra's files would land among the inputs
                raise InputError(f"{where}: holds an input ({inp}); choose another {self.key} (a new or empty "
                                 "folder, e.g. outputs/<name>)")

    # -- run start ----------------------------------------------------------------------
    def prepare(self) -> list[Path]:
        """Remove interrupted writes' ``*.part`` files and the previous run's outputs; start an
        empty manifest. Returns the removed paths."""
        removed = []
        for folder in (self.path, self.path / STAGES):
            if folder.is_dir():
                for p in folder.iterdir():
                    if p.name.startswith(".") and p.name.endswith(PART_SUFFIX) and p.is_file():
                        removed.append(p)
        removed += [p for p in self.previous_outputs() if p.is_file() and p not in self.inputs]
        for p in removed:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        self._remove_empty_stages()
        if removed:
            log.info("run dir %s: removed %d file(s) of the previous run", self.path, len(removed))
        self.written = []
        self._write_manifest()
        return removed

    # -- during the run ------------------------------------------------------------------
    @contextlib.contextmanager
    def recording(self):
        """Record every atomic write under this directory while the block runs."""
        token = _active.set(self)
        try:
            yield self
        finally:
            _active.reset(token)

    def guard(self, path: Path) -> None:
        """InputError when writing ``path`` would replace one of the run's inputs."""
        if path.resolve() in self.inputs:
            raise InputError(f"{path}: refusing to overwrite an input file; choose another {self.key}")

    def record(self, path: Path) -> None:
        p = path.resolve()
        if not _inside(p, self.path) or p.name == MANIFEST:
            return
        rel = p.relative_to(self.path).as_posix()
        if rel not in self.written:
            self.written.append(rel)
            self._write_manifest()

    def discard(self) -> None:
        """Remove every file this run wrote (a run that did not finish leaves none)."""
        for rel in self.written:
            with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                (self.path / rel).unlink()
        self.written = []
        self._remove_empty_stages()
        with contextlib.suppress(OSError):
            self._write_manifest()

    def _remove_empty_stages(self) -> None:
        with contextlib.suppress(OSError):
            (self.path / STAGES).rmdir()  # only when empty

    def _write_manifest(self) -> None:
        """``manifest.json``: the run's outputs, relative to the directory (written atomically)."""
        target = self.path / MANIFEST
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix + PART_SUFFIX, dir=self.path)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump({"outputs": self.written}, fh, indent=1)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
