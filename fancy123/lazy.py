"""Lazy package attributes: a package's ``__init__`` stays light (the registry imports config
classes at every CLI start) while its torch-heavy names load on first use."""
from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_getattr(package: str, names: Mapping[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` for ``package`` that imports ``names[attr]`` (a relative module
    name such as ``".enhancer"``) when ``attr`` is first looked up."""
    def __getattr__(name: str):
        if name in names:
            return getattr(importlib.import_module(names[name], package), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    return __getattr__
