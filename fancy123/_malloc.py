"""Keep freed memory in glibc's heap instead of returning it to the OS.

Every render allocates a few large temporary arrays (z-buffers, id images, gradients). With
glibc's defaults each one above 128 kB-32 MB is a fresh ``mmap``, so the first write to every
4 kB page faults: about 20% of a 6-view render on a 2-core machine. Raising the mmap and trim
thresholds lets those allocations reuse pages that are already mapped. The cost is that the
process keeps the freed memory (up to the thresholds) instead of handing it back.

Set ``FANCY123_MALLOC_TUNING=0`` to leave the allocator alone (e.g. when you embed Fancy123 in a
long-lived service that must release memory, or preload jemalloc/tcmalloc instead).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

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
