"""Process-wide tuning for small CPUs. The command-line entry points apply it; the library never
does: ``import fancy123`` changes no setting of the process that imports it.

Three settings, all only about speed and where files go (results are identical with or without them):

* **OpenMP wait policy** (``OMP_WAIT_POLICY=PASSIVE`` unless already set). torch and numba each
  bring an OpenMP runtime; with the default (active) policy their idle threads spin and starve
  each other on small CPUs (4-10x slower renders on 2 cores). Passive threads sleep at once. A
  short spin (``GOMP_SPINCOUNT=10000-60000``) saves up to ~10% of a render in a lone process but
  makes two concurrent processes (joblib sweeps, ``pytest -n 2``) 1.2-2.6x slower, so it is not
  set. The OpenMP runtime reads the variable when it loads, so this must run **before torch is
  imported**.
* **glibc allocator** (:func:`tune_malloc`). Every render allocates a few large temporary arrays
  (z-buffers, id images, gradients). With glibc's defaults each one above 128 kB-32 MB is a fresh
  ``mmap``, so the first write to every 4 kB page faults: about 20% of a 6-view render on a
  2-core machine. Raising the mmap and trim thresholds lets those allocations reuse pages that
  are already mapped; the process keeps the freed memory (up to the thresholds) instead of
  handing it back. ``FANCY123_MALLOC_TUNING=0`` opts out (e.g. in a long-lived service that must
  release memory, or with jemalloc/tcmalloc preloaded).

* **numba's cache** (:func:`numba_cache_dir`). The CPU kernels are compiled with
  ``cache=True``; by default numba writes its cache beside the sources, i.e. into the
  installed package. The entry points send it to a per-user directory,
  ``$XDG_CACHE_HOME/fancy123/numba`` (``~/.cache/fancy123/numba``), unless
  ``NUMBA_CACHE_DIR`` is already set; where that directory cannot be written, a temporary one
  that is deleted at exit (caching off in effect). numba reads the variable when it loads, so
  this must also run before numba is imported.

Scripts and notebooks that want the same speed call :func:`tune_process` first, before
anything imports torch.
"""
from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import os
import shutil
import sys
import tempfile
import contextlib
import warnings
from pathlib import Path

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
THRESHOLD_BYTES = 256 << 20

_done = False


def tune_malloc() -> bool:
    """Raise glibc's mmap/trim thresholds once per process; False where not applied (other
    C libraries, opted out, or refused)."""
    global _done
    if _done:
        return True
    if os.environ.get("FANCY123_MALLOC_TUNING", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    ok = bool(mallopt(_M_MMAP_THRESHOLD, THRESHOLD_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, 2 * THRESHOLD_BYTES))
    _done = ok
    return ok


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe.", dir=path)
        os.close(fd)
        os.unlink(probe)
        return True
    except OSError:
        return False


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/fancy123`` or ``~/.cache/fancy123``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fancy123"


def numba_cache_dir() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to the per-user cache (or a temporary directory deleted at exit
    when that is not writable) unless the user set it or numba is already loaded; returns the
    directory numba will use (None: left to numba)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return os.environ["NUMBA_CACHE_DIR"]
    if "numba" in sys.modules:
        warnings.warn("fancy123.runtime.tune_process() was called after numba was imported; its cache "
                      "directory is left as is (call it first)", RuntimeWarning, stacklevel=3)
        return None
    target = user_cache_dir() / "numba"
    if not _writable_dir(target):
        target = Path(tempfile.mkdtemp(prefix="fancy123-numba-"))
        atexit.register(shutil.rmtree, target, ignore_errors=True)
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    return str(target)


def tune_process() -> None:
    """Apply the three settings: the passive OpenMP wait policy (if torch is not loaded yet and
    the user set none), :func:`tune_malloc` and :func:`numba_cache_dir`. Safe to call more than once."""
    if "OMP_WAIT_POLICY" not in os.environ:
        if "torch" in sys.modules:
            warnings.warn("fancy123.runtime.tune_process() was called after torch was imported; the "
                          "OpenMP wait policy is left as is (call it first)", RuntimeWarning, stacklevel=2)
        else:
            os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    tune_malloc()
    numba_cache_dir()


@contextlib.contextmanager
def cpu_threads(device, threads: int):
    """Run the block with ``threads`` torch threads on CPU (0 or a CUDA device: unchanged); the
    enhancers' loops are many small tensor ops, where a second intra-op thread costs more sync
    than it gives on 2 cores."""
    import torch

    before = torch.get_num_threads()
    if torch.device(device).type == "cpu" and threads > 0:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
