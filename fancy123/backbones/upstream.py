"""Run modes of backbone plugins: the upstream code and weights, found locally, never downloaded
unless the user allows it.

A plugin's run mode calls the tool's own code, installed by the user from the upstream project
(most are not pip packages: the repository folder goes on ``sys.path``), with weights from a
local folder or the Hugging Face cache. Each missing piece is one line saying what to install
or where the weights go (:class:`~fancy123.state.InputError`).
"""
from __future__ import annotations

import contextlib
import importlib
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import ModuleType

from ..state import InputError

OFFLINE_VARS = ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE", "HF_DATASETS_OFFLINE")


def hf_cache_dir() -> Path:
    """The Hugging Face hub cache: ``$HF_HUB_CACHE``, else ``$HF_HOME/hub``, else
    ``~/.cache/huggingface/hub`` (the hub library's own order)."""
    if os.environ.get("HF_HUB_CACHE"):
        return Path(os.environ["HF_HUB_CACHE"]).expanduser()
    if os.environ.get("HF_HOME"):
        return Path(os.environ["HF_HOME"]).expanduser() / "hub"
    return Path("~/.cache/huggingface/hub").expanduser()


def cached_snapshot(repo_id: str, files: Sequence[str]) -> Path | None:
    """A snapshot folder of hub model ``repo_id`` in the local cache holding every one of
    ``files`` (paths inside the repo), or None. Reads the cache layout only (no network)."""
    snapshots = hf_cache_dir() / f"models--{repo_id.replace('/', '--')}" / "snapshots"
    if not snapshots.is_dir():
        return None
    for snap in sorted(snapshots.iterdir(), key=lambda p: p.stat().st_mtime, reverse=True):
        if all((snap / f).exists() for f in files):
            return snap
    return None


def find_weights(weights: str | None, repo_id: str, files: Sequence[str], tool: str,
                 allow_download: bool) -> str:
    """Where the upstream loader should read the weights: ``weights`` (a folder holding
    ``files``), else the cached snapshot of ``repo_id``, else (only with ``allow_download``)
    ``repo_id`` itself, which the upstream loader downloads. InputError naming the files and
    where they go otherwise."""
    listed = ", ".join(files)
    if weights:
        folder = Path(weights).expanduser()
        missing = [f for f in files if not (folder / f).exists()]
        if not folder.is_dir() or missing:
            what = "is not a folder" if not folder.is_dir() else f"lacks {', '.join(missing)}"
            raise InputError(f"backbone.weights={weights} {what}; {tool} needs {listed} from "
                             f"https://huggingface.co/{repo_id} in that folder")
        return str(folder)
    snap = cached_snapshot(repo_id, files)
    if snap is not None:
        return str(snap)
    if allow_download:
        return repo_id
    raise InputError(f"{tool} weights not found: put {listed} from https://huggingface.co/{repo_id} in a folder "
                     f"and set backbone.weights=DIR, or in the Hugging Face cache ({hf_cache_dir()}, e.g. "
                     f"`huggingface-cli download {repo_id}`); or set backbone.allow_download=true")


def import_upstream(module: str, package_path: str | None, tool: str, install: str) -> ModuleType:
    """Import the upstream module ``module`` (e.g. ``tsr.system``), with ``package_path`` (the
    cloned repository's folder) first on ``sys.path`` when given. InputError saying what to
    install (``install``: where to get it and how) when it cannot be imported."""
    if package_path:
        folder = Path(package_path).expanduser()
        if not folder.is_dir():
            raise InputError(f"backbone.package_path={package_path} is not a folder; {tool} run mode needs "
                             f"{install}")
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        where = f" under backbone.package_path={package_path}" if package_path else ""
        raise InputError(f"{tool} run mode needs the upstream code: {install}, then set "
                         f"backbone.package_path=<its folder> (cannot import {module}{where}: {exc})") from None


@contextlib.contextmanager
def hub_access(allow_download: bool) -> Iterator[None]:
    """Hugging Face libraries offline (``HF_HUB_OFFLINE=1`` ...) for the block unless
    ``allow_download``; the variables are restored afterwards. Enter it before importing the
    upstream code: the hub library reads them when it is first imported."""
    if allow_download:
        yield
        return
    saved = {k: os.environ.get(k) for k in OFFLINE_VARS}
    os.environ.update({k: "1" for k in OFFLINE_VARS})
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
