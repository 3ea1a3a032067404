"""Fancy123: plug-and-play enhancers for single-image-to-3D meshes."""
import os

# torch and numba each bring an OpenMP runtime; with the default (active) wait policy their idle
# threads spin and starve each other on small CPUs (4-10x slower renders on 2 cores). Passive
# threads sleep at once, and waking them for each of the dozens of parallel regions of a render
# costs too; a short spin (libgomp's GOMP_SPINCOUNT, well under a millisecond) keeps them awake
# between back-to-back kernels (measured: 2 ms, about 6%, off a 6-view render + backward).
# Both must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("GOMP_SPINCOUNT", "20000")
from .hookspecs import hookimpl, hookspec  # noqa: F401
from ._malloc import tune_malloc

tune_malloc()  # large render buffers reuse mapped pages (see _malloc.py; FANCY123_MALLOC_TUNING=0 opts out)

__version__ = "0.1.0"
