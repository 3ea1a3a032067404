"""Fancy123: plug-and-play enhancers for single-image-to-3D meshes.

Importing the package changes no process-wide setting (threads, allocator, environment); the
console scripts do that (``fancy123.runtime``).
"""
from .hookspecs import hookimpl, hookspec  # noqa: F401

__version__ = "0.1.0"
