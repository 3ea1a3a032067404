"""Typed configs: each component declares its parameters once, as a dataclass.

A component's config is a dataclass whose fields are made with :func:`param` (default, one
line of documentation, allowed range)::

    @dataclass
    class SharpenConfig:
        strength: float = param(0.5, "unsharp-mask gain", ge=0, le=4)
        radius_px: int = param(2, "blur radius of the mask", ge=1)

The registry stores each dataclass's defaults in Hydra's ConfigStore under the component's
group, so ``enhancers=[sharpen]`` composes them, and :func:`validate` turns the composed node
into an instance before the backbone runs. It checks types, finiteness and ranges itself
(rather than letting OmegaConf convert), so every mistake is one line naming the key and what
it accepts, for single runs and for each job of a multirun alike.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from .state import InputError


class ConfigError(InputError):
    """A config value of the wrong type, not finite, or out of range (one line, names the key)."""


def param(default: Any, doc: str = "", *, ge: float | None = None, gt: float | None = None,
          le: float | None = None, lt: float | None = None, choices: typing.Sequence[Any] | None = None) -> Any:
    """A dataclass field with a default, a one-line ``doc`` and an allowed range.

    ``ge``/``gt``/``le``/``lt`` bound numbers (for lists: every element); ``choices`` lists the
    allowed values. Float fields must always be finite. Mutable defaults (lists, dicts) are
    copied per instance.
    """
    meta = {"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": tuple(choices) if choices else None}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def defaults(cls: type) -> dict[str, Any]:
    """The defaults of a config dataclass as a plain dict (what ConfigStore holds)."""
    return dataclasses.asdict(cls())


def describe(f: dataclasses.Field, hint: Any) -> str:
    """What a field accepts, in words: ``an integer >= 2``, ``one of cpu, cuda``."""
    meta = f.metadata
    if meta.get("choices"):
        return "one of " + ", ".join(str(c) for c in meta["choices"])
    base, optional = _unwrap(hint)
    words = {int: "an integer", float: "a finite number", bool: "true or false", str: "a string"}
    origin = typing.get_origin(base)
    if origin in (list, tuple):
        (elem,) = typing.get_args(base)[:1] or (Any,)
        text = f"a list of {words.get(elem, 'values').split(' ', 1)[-1]}s"
    else:
        text = words.get(base, getattr(base, "__name__", str(base)))
    bounds = [f"{op} {meta[k]:g}" for k, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"))
              if meta.get(k) is not None]
    if bounds:
        text += " " + " and ".join(bounds)
    return text + (" (or null)" if optional else "")


def _unwrap(hint: Any) -> tuple[Any, bool]:
    """(type, optional) of ``T`` or ``T | None``."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, getattr(__import__("types"), "UnionType", None)) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else Any), True
    return hint, False


def _coerce(value: Any, hint: Any) -> Any:
    """``value`` as ``hint`` or raise ValueError (no lossy conversions: 2.5 is no integer)."""
    base, optional = _unwrap(hint)
    if value is None:
        if optional or base is Any:
            return None
        raise ValueError
    origin = typing.get_origin(base)
    if origin in (list, tuple):
        if isinstance(value, ListConfig):
            value = OmegaConf.to_container(value, resolve=True)
        if not isinstance(value, (list, tuple)):
            raise ValueError
        (elem,) = typing.get_args(base)[:1] or (Any,)
        return [_coerce(v, elem) for v in value]
    if base is bool:
        if isinstance(value, bool):
            return value
        raise ValueError
    if base is int:
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ValueError
    if base is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError
        value = float(value)
        if not math.isfinite(value):
            raise ValueError
        return value
    if base is str:
        if isinstance(value, str):
            return value
        raise ValueError
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value


def _in_range(value: Any, meta: dict) -> bool:
    items = value if isinstance(value, list) else [value]
    for v in items:
        if meta.get("choices") and v not in meta["choices"]:
            return False
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if meta.get("ge") is not None and not v >= meta["ge"]:
                return False
            if meta.get("gt") is not None and not v > meta["gt"]:
                return False
            if meta.get("le") is not None and not v <= meta["le"]:
                return False
            if meta.get("lt") is not None and not v < meta["lt"]:
                return False
    return True


def validate(node: Any, cls: type, key: str) -> Any:
    """An instance of the config dataclass ``cls`` from a composed node (DictConfig, dict or None).

    Missing keys take their defaults. Raises :class:`ConfigError` with one line, e.g.
    ``enhancers.appearance.grid=abc: must be an integer >= 2``, for a value of the wrong type,
    a non-finite float, a value out of range or an unknown key. ``key`` is the node's dotted
    path, used in messages.
    """
    if isinstance(node, cls):
        values = dataclasses.asdict(node)
    elif node is None:
        values = {}
    elif isinstance(node, DictConfig):
        values = OmegaConf.to_container(node, resolve=True)
    elif isinstance(node, dict):
        values = dict(node)
    else:
        raise ConfigError(f"{key}: expected a group of settings, got {node!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{key}.{unknown[0]}: unknown setting; {key} has {', '.join(sorted(names))}")
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in values:
            continue
        raw = values[f.name]
        try:
            value = _coerce(raw, hints[f.name])
        except ValueError:
            value = None
            ok = False
        else:
            ok = value is None or _in_range(value, f.metadata)
        if not ok:
            shown = "null" if raw is None else raw
            raise ConfigError(f"{key}.{f.name}={shown}: must be {describe(f, hints[f.name])}")
        out[f.name] = value
    return cls(**out)


def documented(cls: type) -> list[tuple[str, Any, str, str]]:
    """(name, default, accepted values, doc) per field, for help texts and docs."""
    hints = typing.get_type_hints(cls)
    inst = cls()
    return [(f.name, getattr(inst, f.name), describe(f, hints[f.name]), f.metadata.get("doc", ""))
            for f in dataclasses.fields(cls)]
