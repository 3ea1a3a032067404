"""The key of one object's cached rows (``objects/<name>/result.json``).

A row is reused only when nothing it depends on changed:

- ``config``: the resolved run config with ``eval`` and ``data``, less what only picks
  objects or runs the job (``data.names``, ``data.shard``, ``data.num_shards``, ``hydra``,
  ``progress``, and ``backbone.object``, ``backbone.sample``, ``backbone.input`` and
  ``input``, which evaluation sets per object), so sharded and
  resumed runs share rows;
- ``object``: the name and a digest of the contents of every file in the object's folder;
- ``outputs`` (a backbone's real outputs, import mode): the contents of the object's sample
  files under ``backbone.outputs``, of its input picture under ``data.inputs`` and of the
  pictures' ``inputs.json`` (their camera);
- ``code``: :func:`code_version`, the package version with a digest of its source, plus the
  versions of the libraries that compute the numbers and the source of plugin components the
  run uses (every ``*.py`` and ``*.yaml`` of each such plugin's package);
- ``weights``: path, size and modification time of every network file the metrics read
  (``weight_files()`` of each metric; large files, so not read whole).
"""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import inspect
import json
import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

import fancy123

from ..registry import Registry

SELECTION_KEYS = ("names", "shard", "num_shards")  # data.* keys that pick objects, not change a row
JOB_KEYS = ("hydra", "progress", "input")  # input: evaluation sets it per object (import mode)
PER_OBJECT_BACKBONE_KEYS = ("object", "sample", "input")  # backbone.* keys evaluation sets per object
LIBRARIES = ("torch", "numpy", "scipy", "kornia", "numba", "trimesh", "omegaconf")
PACKAGE_DIR = Path(fancy123.__file__).resolve().parent


def _digest(chunks) -> str:
    h = hashlib.blake2b(digest_size=16)
    for chunk in chunks:
        h.update(chunk if isinstance(chunk, bytes) else str(chunk).encode())
        h.update(b"\0")
    return h.hexdigest()


def _files_digest(files: list[Path], root: Path) -> str:
    def chunks():
        for f in files:
            yield f.relative_to(root).as_posix()
            with open(f, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    yield block
    return _digest(chunks())


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """Digest of the package's source files (``*.py`` and ``*.yaml`` under ``fancy123/``)."""
    files = sorted(p for ext in ("*.py", "*.yaml") for p in PACKAGE_DIR.rglob(ext) if "__pycache__" not in p.parts)
    return _files_digest(files, PACKAGE_DIR)


def code_version() -> str:
    """``<fancy123.__version__>+<source digest>``: changes whenever the package's code does."""
    return f"{fancy123.__version__}+{source_digest()}"


def library_versions() -> dict[str, str]:
    """Installed versions of the libraries the numbers come from (absent ones: "none")."""
    out = {}
    for name in LIBRARIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "none"
    return out


def object_digest(obj_dir: Path) -> str:
    """Digest of the relative path and contents of every file under ``obj_dir`` (hidden ones
    left out), so an edited texture, mesh or material invalidates the object's rows."""
    obj_dir = Path(obj_dir)
    files = sorted(p for p in obj_dir.rglob("*") if p.is_file()
                   and not any(part.startswith(".") for part in p.relative_to(obj_dir).parts))
    return _files_digest(files, obj_dir)


def weight_fingerprint(metrics: dict) -> dict[str, list]:
    """Per metric that reads network files: ``[[path, size, mtime_ns], ...]``. A metric whose
    files are missing raises FileNotFoundError (saying where to put them) here, before any
    object runs."""
    out = {}
    for name, fn in metrics.items():
        files = getattr(fn, "weight_files", None)
        if files is None:
            continue
        out[name] = [[str(Path(p).resolve()), Path(p).stat().st_size, Path(p).stat().st_mtime_ns] for p in files()]
    return out


def _package_files(target, source: Path) -> tuple[list[Path], Path]:
    """The ``*.py`` and ``*.yaml`` files of the top-level package that defines ``target`` (a
    plugin's importer and convention modules count, not only the file it is defined in), and
    that package's folder; ``[source]`` for a module outside any package."""
    top = sys.modules.get(str(getattr(target, "__module__", "") or "").split(".")[0])
    init = Path(getattr(top, "__file__", "") or "")
    if init.name != "__init__.py":
        return [source], source.parent
    folder = init.parent
    files = sorted(p for ext in ("*.py", "*.yaml") for p in folder.rglob(ext) if "__pycache__" not in p.parts)
    return files, folder


def plugin_sources(cfg: DictConfig, registry: Registry, metrics: list[str]) -> dict[str, str]:
    """Digest of the source file of each component the run uses that lives outside this package
    (a plugin's backbone, enhancers, renderer, metrics); built-ins are in :func:`code_version`."""
    used = [("backbone", cfg.backbone.name)] + [("enhancer", str(e)) for e in (cfg.get("enhancers") or {})]
    used += [("metric", m) for m in metrics]
    if cfg.get("renderer") is not None and cfg.renderer.get("name"):
        used.append(("renderer", cfg.renderer.name))
    out = {}
    for kind, name in used:
        obj = registry.get(kind, name).obj
        target = obj._target() if hasattr(type(obj), "_target") else obj  # a lazily imported built-in
        try:
            source = Path(inspect.getsourcefile(target if callable(target) else type(target)) or "")
        except (TypeError, OSError):  # no Python source (a C extension, a REPL object): the name only
            continue
        if source.is_file() and PACKAGE_DIR not in source.resolve().parents:
            out[f"{kind}/{name}"] = _files_digest(*_package_files(target, source))
    return out


def run_config(cfg: DictConfig) -> dict:
    """The part of the resolved config that an object's rows depend on (see module doc)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    for k in JOB_KEYS:
        c.pop(k, None)
    if isinstance(c.get("data"), dict):
        for k in SELECTION_KEYS:
            c["data"].pop(k, None)
    if isinstance(c.get("backbone"), dict):
        for k in PER_OBJECT_BACKBONE_KEYS:
            c["backbone"].pop(k, None)
    return c


def run_parts(cfg: DictConfig, registry: Registry, metrics: dict) -> dict:
    """The parts of the key shared by every object of a run (computed once per run)."""
    return {"config": _digest([json.dumps(run_config(cfg), sort_keys=True, default=str)]),
            "code": _digest([code_version(), json.dumps(library_versions(), sort_keys=True),
                             json.dumps(plugin_sources(cfg, registry, list(metrics)), sort_keys=True)]),
            "weights": _digest([json.dumps(weight_fingerprint(metrics), sort_keys=True)])}


def key_parts(shared: dict, name: str, obj_dir: Path) -> dict:
    """All parts of one object's key: ``shared`` (:func:`run_parts`) plus the object's own."""
    return {**shared, "object": _digest([name, object_digest(obj_dir)])}


def outputs_digest(name: str, outputs: Path, files: list[Path], picture: Path, meta: Path | None = None) -> str:
    """The ``outputs`` part of an imported backbone's key: the contents of the object's sample
    ``files`` (paths relative to ``outputs``), of its input ``picture`` and of the pictures'
    ``meta`` file (``inputs.json``: the input camera that evaluation reads)."""
    seen = _files_digest([picture], picture.parent) if picture.is_file() else "no picture"
    camera = _files_digest([meta], meta.parent) if meta is not None and meta.is_file() else "no inputs file"
    return _digest([name, _files_digest(sorted(files), Path(outputs)), seen, camera])


def cache_key(parts: dict) -> str:
    """The key stored with an object's rows."""
    return _digest([json.dumps(parts, sort_keys=True)])


def changed_parts(old: dict | None, new: dict) -> list[str]:
    """Names of the parts that differ (for the log line saying why an object is recomputed)."""
    if not old:
        return ["no earlier key"]
    return [k for k in new if old.get(k) != new[k]] or ["key"]
