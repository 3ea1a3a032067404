"""The numba CPU kernels of the ``torch`` renderer, one file per op, each autograd Function
beside its kernels. The renderer (``torch_backend.TorchRenderer``) uses them for CPU tensors
unless its config says ``cpu_kernels: false``; ``fancy123.render.reference`` is the plain-torch
form they equal (tests compare the two renderers' images and gradients).

- ``raster.py``: triangle-id search (z-buffer) and foreground compaction (every device);
- ``barycentrics.py``: perspective-correct barycentrics and their gradient;
- ``interpolate.py``: barycentric interpolation at the foreground pixels;
- ``antialias.py``: silhouette edge search, crossing fractions, blend;
- ``composite.py``: ``render_rgba`` in one pass (shading at the foreground, composite + blend);
- ``texture.py``: forward-only bilinear lookup.
"""
