"""Fancy123: plug-and-play enhancers for single-image-to-3D meshes."""
import os

# torch and numba each bring an OpenMP runtime; with the default (active) wait policy their idle
# threads spin and starve each other on small CPUs (4-10x slower renders on 2 cores). Passive
# threads sleep at once. (A short spin, GOMP_SPINCOUNT=10000-60000, saves up to ~10% of a
# render in a lone process but makes two concurrent ones 1.2-2.6x slower: docs/benchmarks.md,
# "Thread wake-ups".) Must be set before torch is imported.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
from .hookspecs import hookimpl, hookspec  # noqa: F401
from ._malloc import tune_malloc

tune_malloc()  # large render buffers reuse mapped pages (see _malloc.py; FANCY123_MALLOC_TUNING=0 opts out)

__version__ = "0.1.0"
