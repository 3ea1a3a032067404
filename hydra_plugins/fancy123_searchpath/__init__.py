"""Hydra SearchPathPlugin: adds the config folders of every fancy123 plugin (built-in or
installed) to Hydra's search path and stores the components' config dataclasses' defaults in
the ConfigStore (:func:`fancy123.registry.store_configs`), so installing a plugin adds its
config groups, whichever way the config is composed (CLI, compose API, ``fancy123.run``)."""
from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class Fancy123SearchPathPlugin(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        from fancy123.registry import config_dirs, store_configs

        store_configs()
        for d in config_dirs():
            search_path.append(provider="fancy123-plugin", path=f"file://{d}")
