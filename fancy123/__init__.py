"""Fancy123: plug-and-play enhancers for single-image-to-3D meshes."""
import os

# torch and numba each bring an OpenMP runtime; with the default (active) wait policy their idle
# threads spin and starve each other on small CPUs (4-10x slower renders on 2 cores). Passive
# threads sleep at once, and waking them for each of the dozens of parallel regions of a render
# costs too (on a VM, waking a halted virtual CPU goes through the host). A short spin (libgomp's
# GOMP_SPINCOUNT: 60000 pauses, about 1 ms here, a fifth of libgomp's default) keeps them awake
# between back-to-back kernels: a 6-view render + backward is about 10% faster than fully passive
# on a quiet host, 20-30% on a busy one.
# Both must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("GOMP_SPINCOUNT", "60000")
from .hookspecs import hookimpl, hookspec  # noqa: F401
from ._malloc import tune_malloc

tune_malloc()  # large render buffers reuse mapped pages (see _malloc.py; FANCY123_MALLOC_TUNING=0 opts out)

__version__ = "0.1.0"
