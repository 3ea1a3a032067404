"""Fancy123: plug-and-play enhancers for single-image-to-3D meshes."""
from .hookspecs import hookimpl, hookspec  # noqa: F401

__version__ = "0.1.0"
