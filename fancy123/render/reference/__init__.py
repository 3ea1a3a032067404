"""The plain-torch implementation of the renderer ops: the reference the CPU kernels
(``fancy123.render.cpu``) are checked against, and what the ``torch`` renderer runs on CUDA
tensors (or everywhere with ``cpu_kernels: false``). Every function is device-agnostic and
differentiable through torch's autograd; shapes are in the docstrings.

- ``raster.py``: perspective-correct barycentrics of the foreground pixels;
- ``interpolate.py``: barycentric interpolation (``interpolate``, ``barycentric_mix``);
- ``texture.py``: bilinear texture lookup;
- ``antialias.py``: silhouette edge search, crossing fractions, blend.

The triangle-id search itself has no torch form: it is always ``cpu/raster.py``.
"""
