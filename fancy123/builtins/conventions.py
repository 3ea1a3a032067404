"""The built-in convention (InstantMesh's, the default of the ``mesh`` and ``simulated``
backbones), registered through the same hook a backbone plugin uses for its own."""
from ..hookspecs import hookimpl


@hookimpl
def fancy123_register_conventions(register):
    from ..conventions import BUILTIN_CONVENTIONS
    for convention in BUILTIN_CONVENTIONS:
        register(convention)
