"""The plugin manager, the registry of named components, and their configs in Hydra.

Plugins come from three places, in this order: the built-ins (``fancy123.builtins``), the
entry-point group ``fancy123`` (limited by ``$FANCY123_PLUGINS``, a comma list; empty = none),
and plugins registered at run time with :func:`get_plugin_manager().register`.

A component registered with a config dataclass (``register(name, fn, description,
config=Cls)``) gets its defaults stored in Hydra's ConfigStore under its group
(:func:`store_configs`): ``backbone/<name>``, ``enhancers/<name>`` (nested under ``<name>``),
``renderer/<name>``. Plain defaults are stored, not the dataclass: :func:`fancy123.config.validate`
checks the composed node, with one-line messages.
"""
from __future__ import annotations

import dataclasses
import importlib
import os
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

import pluggy

from . import hookspecs

KINDS = ("backbone", "enhancer", "renderer", "metric")
# kind -> Hydra config group of its settings (metrics have none: ``eval.metrics`` lists names)
GROUPS = {"backbone": "backbone", "enhancer": "enhancers", "renderer": "renderer"}
ENTRY_POINT_GROUP = "fancy123"
# Parts of a State an enhancer may need and a backbone may provide, with what they are.
STATE_PARTS = {
    "views": "multiview (MV) images with their cameras",
    "normals": "MV normal maps",
}
BUILTIN_MODULES = (
    "fancy123.builtins.backbones",
    "fancy123.builtins.enhancers",
    "fancy123.builtins.renderers",
    "fancy123.builtins.metrics",
    "fancy123.builtins.artifacts",
    "fancy123.builtins.conventions",
)


class PluginError(RuntimeError):
    """A plugin could not be loaded, or two plugins claim the same component name."""


@dataclass(frozen=True)
class Component:
    name: str
    kind: str
    obj: Any
    plugin: str
    source: str  # "builtin" or "entry-point" or "runtime"
    description: str = ""
    config: type | None = None  # the settings dataclass (fancy123.config), or None: a plain DictConfig
    # What an enhancer needs from the state (names in STATE_PARTS), e.g. {"views"}.
    needs: frozenset = frozenset()
    # What a backbone's state holds: a set of STATE_PARTS names, or a callable of the backbone's
    # settings giving one (``mesh`` has views only when ``backbone.views`` is set); None: unknown,
    # nothing is checked before the run.
    provides: Any = None
    # Enhancers that cannot apply to a backbone's output: name -> why (one sentence).
    refuses: Any = None

    def provided(self, settings: Any) -> frozenset | None:
        """The state parts this backbone provides with these settings (None: unknown)."""
        p = self.provides(settings) if callable(self.provides) else self.provides
        return None if p is None else frozenset(p)

    def as_dict(self) -> dict[str, str]:
        return {"name": self.name, "kind": self.kind, "plugin": self.plugin, "source": self.source,
                "description": self.description}


class Register:
    """The callable handed to ``fancy123_register_*`` hooks:
    ``register(name, obj, description="", config=None)``; ``config`` is the component's settings
    dataclass (fields made with :func:`fancy123.config.param`)."""

    def __init__(self, registry: "Registry", kind: str, plugin: str, source: str):
        self._registry, self.kind, self.plugin, self.source = registry, kind, plugin, source

    def __call__(self, name: str, obj: Any, description: str = "", config: type | None = None, *,
                 needs=(), provides=None, refuses=None) -> None:
        where = f"{self.kind} {name!r} from plugin {self.plugin!r}"
        if config is not None and not (dataclasses.is_dataclass(config) and isinstance(config, type)):
            raise PluginError(f"{where}: config= must be a dataclass type, got {config!r}")
        if config is not None and self.kind not in GROUPS:
            raise PluginError(f"{where}: {self.kind}s take no config")
        if needs and self.kind != "enhancer":
            raise PluginError(f"{where}: only enhancers declare needs=")
        if (provides is not None or refuses) and self.kind != "backbone":
            raise PluginError(f"{where}: only backbones declare provides= and refuses=")
        for part in set(needs) | (set() if provides is None or callable(provides) else set(provides)):
            if part not in STATE_PARTS:
                raise PluginError(f"{where}: unknown state part {part!r}; known: {', '.join(STATE_PARTS)}")
        self._registry.add(Component(name, self.kind, obj, self.plugin, self.source, description, config,
                                     frozenset(needs), provides, dict(refuses or {})))


class Registry:
    def __init__(self) -> None:
        self._items: dict[tuple[str, str], Component] = {}

    def add(self, comp: Component) -> None:
        key = (comp.kind, comp.name)
        if key in self._items:
            old = self._items[key]
            raise PluginError(f"{comp.kind} {comp.name!r} from plugin {comp.plugin!r} clashes with the one "
                              f"from plugin {old.plugin!r}; rename one of them")
        self._items[key] = comp

    def get(self, kind: str, name: str) -> Component:
        try:
            return self._items[(kind, name)]
        except KeyError:
            known = ", ".join(sorted(n for k, n in self._items if k == kind)) or "none"
            raise PluginError(f"unknown {kind} {name!r}; registered: {known} "
                              f"(see `fancy123 plugins`)") from None

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self._items if k == kind)

    def all(self) -> list[Component]:
        return sorted(self._items.values(), key=lambda c: (KINDS.index(c.kind), c.name))


def _entry_point_plugins() -> list[tuple[str, Any]]:
    wanted = os.environ.get("FANCY123_PLUGINS")
    allowed = None if wanted is None else {w.strip() for w in wanted.split(",") if w.strip()}
    out = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if allowed is not None and ep.name not in allowed:
            continue
        try:
            out.append((ep.name, ep.load()))
        except Exception as exc:
            raise PluginError(f"entry point {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
    return out


_PM: pluggy.PluginManager | None = None
_SOURCES: dict[str, str] = {}


def get_plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager, created on first use."""
    global _PM
    if _PM is None:
        pm = pluggy.PluginManager("fancy123")
        pm.add_hookspecs(hookspecs)
        for modname in BUILTIN_MODULES:
            pm.register(importlib.import_module(modname), name=modname)
            _SOURCES[modname] = "builtin"
        for name, plugin in _entry_point_plugins():
            if pm.has_plugin(name):
                raise PluginError(f"entry point {name!r} is registered twice")
            pm.register(plugin, name=name)
            _SOURCES[name] = "entry-point"
        _PM = pm
    return _PM


def reset_plugin_manager() -> None:
    """Forget loaded plugins (tests; after installing a plugin package at run time)."""
    global _PM
    _PM = None
    _SOURCES.clear()
    _CONVENTIONS.clear()


_CONVENTIONS: dict[int, tuple[pluggy.PluginManager, tuple, dict]] = {}


def conventions(pm: pluggy.PluginManager | None = None) -> dict[str, Any]:
    """Every plugin's conventions by name (``fancy123_register_conventions``), collected once
    per plugin manager and set of registered plugins.

    Raises:
        PluginError: two plugins register the same name, or a plugin registers something that
            is not a :class:`fancy123.conventions.Convention`.
    """
    from .conventions import Convention
    pm = pm or get_plugin_manager()
    plugins = tuple(sorted(str(name) for name, _ in pm.list_name_plugin()))
    cached = _CONVENTIONS.get(id(pm))
    if cached is not None and cached[0] is pm and cached[1] == plugins:
        return cached[2]
    found: dict[str, Convention] = {}
    owner: dict[str, str] = {}
    for impl in pm.hook.fancy123_register_conventions.get_hookimpls():
        def register(conv, _plugin=impl.plugin_name):
            if not isinstance(conv, Convention):
                raise PluginError(f"plugin {_plugin!r} registered {type(conv).__name__}, not a Convention")
            if conv.name in found:
                raise PluginError(f"convention {conv.name!r} from plugin {_plugin!r} clashes with the one "
                                  f"from plugin {owner[conv.name]!r}; rename one of them")
            found[conv.name], owner[conv.name] = conv, _plugin
        impl.function(register=register)
    _CONVENTIONS[id(pm)] = (pm, plugins, found)
    return found


def build_registry(pm: pluggy.PluginManager | None = None) -> Registry:
    """Call every plugin's ``fancy123_register_*`` hooks, recording which plugin gave what."""
    pm = pm or get_plugin_manager()
    reg = Registry()
    for kind in KINDS:
        hook = getattr(pm.hook, f"fancy123_register_{kind}s")
        for impl in hook.get_hookimpls():
            impl.function(register=Register(reg, kind, impl.plugin_name, _SOURCES.get(impl.plugin_name, "runtime")))
    return reg


def config_dirs(pm: pluggy.PluginManager | None = None) -> list[str]:
    """Every plugin's Hydra config folders (built-ins first)."""
    pm = pm or get_plugin_manager()
    dirs: list[str] = []
    for result in reversed(pm.hook.fancy123_config_dirs()):  # pluggy calls last-registered first
        dirs.extend(str(d) for d in result)
    return dirs


def component_node(comp: Component) -> dict[str, Any]:
    """The composed-config defaults of a component with a config class, as its group holds them."""
    from .config import defaults
    values = defaults(comp.config)
    if comp.kind == "enhancer":
        return {comp.name: values}  # enhancers is a list group: each nests under its name
    return {"name": comp.name, **values}


def store_configs(registry: Registry | None = None) -> None:
    """Put the run's and every configured component's defaults into Hydra's ConfigStore.

    Called by the fancy123 SearchPathPlugin whenever Hydra builds a config loader (the CLIs,
    the compose API, :func:`fancy123.run`), so every way of composing sees the same groups.
    Root entries: ``run_defaults`` (:class:`fancy123.conf.run.RunConfig`) and ``data_defaults``
    (``data``: :class:`fancy123.eval.config.DataConfig`); group ``eval/default``
    (:class:`fancy123.eval.config.EvalConfig`).
    """
    from hydra.core.config_store import ConfigStore

    from .conf.run import RunConfig
    from .config import defaults
    from .eval.config import DataConfig, EvalConfig

    cs = ConfigStore.instance()
    cs.store(name="run_defaults", node=defaults(RunConfig), provider="fancy123")
    cs.store(name="data_defaults", node={"data": defaults(DataConfig)}, provider="fancy123")
    cs.store(group="eval", name="default", node=defaults(EvalConfig), provider="fancy123")
    registry = registry or build_registry()
    for comp in registry.all():
        if comp.config is not None:
            cs.store(group=GROUPS[comp.kind], name=comp.name, node=component_node(comp), provider=comp.plugin)
