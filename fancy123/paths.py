"""Where optional external data lives. Nothing here is required by the demo or core tests."""
from __future__ import annotations

import os
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_OBJECT = REPO_ROOT / "examples" / "gso" / "My_First_Rolling_Lion"
if not EXAMPLE_OBJECT.exists():  # a non-editable install: pyproject's data-files put it under the prefix
    EXAMPLE_OBJECT = Path(sys.prefix) / "share" / "fancy123" / "examples" / "gso" / "My_First_Rolling_Lion"


def _shared_default(sub: str) -> Path | None:
    candidate = REPO_ROOT.parent / "shared" / sub
    return candidate if candidate.exists() else None


def gso_root() -> Path | None:
    """Folder of GSO-layout objects: ``$FANCY123_GSO_ROOT``, else ``../shared/gso`` beside the repo."""
    env = os.environ.get("FANCY123_GSO_ROOT")
    return Path(env) if env else _shared_default("gso")


def weights_dir() -> Path | None:
    """Folder with network weights (LPIPS ...): ``$FANCY123_WEIGHTS_DIR``, else ``../shared/weights``."""
    env = os.environ.get("FANCY123_WEIGHTS_DIR")
    return Path(env) if env else _shared_default("weights")


def weight_file(name: str, explicit: str | os.PathLike | None = None, what: str = "weights") -> Path | None:
    """A network weight file: ``explicit`` when given (which must exist), else ``name`` in
    :func:`weights_dir`, else None (the caller says how to get it).

    Raises:
        FileNotFoundError: ``explicit`` was given but is not a file.
    """
    if explicit is not None:
        p = Path(explicit)
        if not p.is_file():
            raise FileNotFoundError(f"{what} not found: {p} does not exist")
        return p
    root = weights_dir()
    return root / name if root is not None and (root / name).is_file() else None
