"""Fancy123: plug-and-play enhancers for single-image-to-3D meshes.

Importing the package changes no process-wide setting (threads, allocator, environment); the
console scripts do that (``fancy123.runtime``).
"""
from .hookspecs import hookimpl, hookspec  # noqa: F401

__version__ = "0.1.0"


def run(backbone=None, enhancers=None, out_dir=None, **settings):
    """Run a backbone and enhancers with the config the CLI composes; returns the RunResult
    (final state, history, run directory). Full reference: :func:`fancy123.api.run`."""
    from .api import run as _run  # imported on call: `import fancy123` stays light
    return _run(backbone, enhancers, out_dir, **settings)
