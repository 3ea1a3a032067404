"""Atomic file writes: every output of a run goes through :func:`atomic_write`."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from . import rundir


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike):
    """Yield a temporary path next to ``path``; rename it over ``path`` only if the block
    succeeds, so a crash never leaves a half-written file that looks complete.

    The temporary file is ``.<stem>.<random><suffix>.part``; the next run into the directory
    removes those an interrupted write left (:class:`fancy123.io.rundir.RunDir`). During a run,
    the path is refused when it is one of the run's inputs and recorded in the run's manifest."""
    path = Path(path)
    run = rundir.active()
    if run is not None:
        run.guard(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix + rundir.PART_SUFFIX, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    if run is not None:
        run.record(path)
