"""Typed configs: each component declares its parameters once, as a dataclass.

A component's config is a dataclass whose fields are made with :func:`param` (default, one
line of documentation, allowed range)::

    @dataclass
    class SharpenConfig:
        strength: float = param(0.5, "unsharp-mask gain", ge=0, le=4)
        radius_px: int = param(2, "blur radius of the mask", ge=1)

The registry stores each dataclass's :func:`defaults` in Hydra's ConfigStore under the
component's group, so ``enhancers=[sharpen]`` composes them, and :func:`validate` turns the
composed node into an instance before the backbone runs. It checks types, finiteness and
ranges itself (rather than letting OmegaConf convert), so every mistake is one line naming the
key and what it accepts, for single runs and for each job of a multirun alike.

Besides ranges, a field may be ``required`` (the composed node holds ``???`` until the user sets
it), may ``follow`` another key of the composed config (the node holds an interpolation such as
``${seed}``; the dataclass default is what Python callers get), or may be a whole section: a
nested config dataclass made with :func:`section`. This module imports no torch: config
classes are imported when the registry is built.
"""
from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from .errors import InputError

MISSING = "???"  # OmegaConf's marker of a required value nobody set


class ConfigError(InputError):
    """A config value of the wrong type, not finite, or out of range (one line, names the key)."""


def param(default: Any, doc: str = "", *, ge: float | None = None, gt: float | None = None,
          le: float | None = None, lt: float | None = None, choices: typing.Sequence[Any] | None = None,
          pattern: str | None = None, accepts: str | None = None, follows: str | None = None,
          required: bool = False) -> Any:
    """A dataclass field with a default, a one-line ``doc`` and what it accepts.

    Args:
        ge, gt, le, lt: bounds of numbers (for lists: of every element).
        choices: the allowed values.
        pattern: a regular expression the whole string must match (``accepts`` says it in words).
        accepts: the accepted values in words, replacing the generated description.
        follows: an interpolation the composed config holds instead of ``default``
            (``"${seed}"``: the value follows the top-level ``seed``).
        required: the composed config holds ``???``; validation fails until it is set.

    Float fields must always be finite. Mutable defaults (lists, dicts) are copied per instance.
    """
    meta = {"doc": doc, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": tuple(choices) if choices else None,
            "pattern": pattern, "accepts": accepts, "follows": follows, "required": required}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def section(cls: type, doc: str = "") -> Any:
    """A field holding a nested config dataclass (``output.report``: ``output`` is a section)."""
    return dataclasses.field(default_factory=cls, metadata={"doc": doc, "section": True})


def defaults(cls: type) -> dict[str, Any]:
    """The composed-config defaults of a config dataclass as a plain dict (what ConfigStore
    holds): the dataclass defaults, with ``follows`` interpolations and ``???`` for required
    fields, sections nested."""
    inst = cls()
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if meta.get("section"):
            out[f.name] = defaults(type(getattr(inst, f.name)))
        elif meta.get("required"):
            out[f.name] = MISSING
        elif meta.get("follows"):
            out[f.name] = meta["follows"]
        else:
            value = getattr(inst, f.name)
            out[f.name] = list(value) if isinstance(value, (list, tuple)) else value
    return out


def describe(f: dataclasses.Field, hint: Any) -> str:
    """What a field accepts, in words: ``an integer >= 2``, ``one of cpu, cuda``."""
    meta = f.metadata
    base, optional = _unwrap(hint)
    null = " (or null)" if optional else ""
    if meta.get("accepts"):
        return meta["accepts"] + null
    if meta.get("choices"):
        return "one of " + ", ".join(str(c) for c in meta["choices"]) + null
    words = {int: "an integer", float: "a finite number", bool: "true or false", str: "a string"}
    origin = typing.get_origin(base)
    if origin in (list, tuple):
        (elem,) = typing.get_args(base)[:1] or (Any,)
        plural = {int: "integers", float: "finite numbers", bool: "booleans", str: "strings"}
        text = f"a list of {plural.get(elem, 'values')}"
    else:
        text = words.get(base, getattr(base, "__name__", str(base)))
    bounds = [f"{op} {meta[k]:g}" for k, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"))
              if meta.get(k) is not None]
    if bounds:
        text += " " + " and ".join(bounds)
    if meta.get("pattern"):
        text += f" matching {meta['pattern']}"
    return text + null


def _unwrap(hint: Any) -> tuple[Any, bool]:
    """(type, optional) of ``T`` or ``T | None``."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, getattr(types, "UnionType", None)) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else Any), True
    return hint, False


def _coerce(value: Any, hint: Any) -> Any:
    """``value`` as ``hint`` or raise ValueError (no lossy conversions: 2.5 is no integer; an
    integer is taken as a string's digits, as in ``backbone.sample=0``)."""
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
        if isinstance(value, int) and not isinstance(value, bool):  # sample=0: Hydra reads it as a number
            return str(value)
        raise ValueError
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    return value


def _in_range(value: Any, meta: dict) -> bool:
    items = value if isinstance(value, list) else [value]
    for v in items:
        if meta.get("choices") and v not in meta["choices"]:
            return False
        if meta.get("pattern") and not (isinstance(v, str) and re.fullmatch(meta["pattern"], v)):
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


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def as_dict(node: Any, key: str) -> dict[str, Any]:
    """A composed node (DictConfig, dict or None) as a plain dict with interpolations resolved;
    ConfigError (one line, naming ``key``) for a broken interpolation or a node that is no group."""
    if node is None:
        return {}
    if isinstance(node, DictConfig):
        try:
            return OmegaConf.to_container(node, resolve=True)
        except Exception as exc:  # a broken interpolation, e.g. ${nope}
            raise ConfigError(f"{key or 'config'}: {str(exc).splitlines()[0]}") from None
    if isinstance(node, dict):
        return dict(node)
    raise ConfigError(f"{key}={node}: must be a group of settings")


def _values(node: Any, cls: type, key: str) -> dict[str, Any]:
    if isinstance(node, cls):
        return {f.name: getattr(node, f.name) for f in dataclasses.fields(cls)}
    return as_dict(node, key)


def validate(node: Any, cls: type, key: str) -> Any:
    """An instance of the config dataclass ``cls`` from a composed node (DictConfig, dict,
    instance or None).

    Missing keys take their defaults. Raises :class:`ConfigError` with one line, e.g.
    ``enhancers.appearance.grid=abc: must be an integer >= 2``, for a value of the wrong type,
    a non-finite float, a value out of range, a required value not set or an unknown key.
    ``key`` is the node's dotted path (``""`` for the root), used in messages.
    """
    values = _values(node, cls, key)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"{_join(key, str(unknown[0]))}: unknown setting; {key or 'the config'} has "
                          f"{', '.join(sorted(names))}")
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in values:
            continue
        raw = values[f.name]
        full = _join(key, f.name)
        if f.metadata.get("section"):
            out[f.name] = validate(raw, hints[f.name], full)
            continue
        if isinstance(raw, str) and raw == MISSING:
            raise ConfigError(f"{full}: not set; give {full}=<{describe(f, hints[f.name])}>")
        try:
            value = _coerce(raw, hints[f.name])
        except ValueError:
            value = None
            ok = False
        else:
            ok = value is None or _in_range(value, f.metadata)
        if not ok:
            shown = "null" if raw is None else raw
            raise ConfigError(f"{full}={shown}: must be {describe(f, hints[f.name])}")
        out[f.name] = value
    return cls(**out)


def documented(cls: type, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """(dotted name, default, accepted values, doc) per field (sections flattened), for help
    texts and docs."""
    hints = typing.get_type_hints(cls)
    inst = cls()
    rows: list[tuple[str, Any, str, str]] = []
    for f in dataclasses.fields(cls):
        name = _join(prefix, f.name)
        if f.metadata.get("section"):
            rows += documented(hints[f.name], name)
            continue
        default = f.metadata.get("follows") or (MISSING if f.metadata.get("required") else getattr(inst, f.name))
        rows.append((name, default, describe(f, hints[f.name]), f.metadata.get("doc", "")))
    return rows
