"""Conventions come from the fancy123_register_conventions hook, built-ins and plugins alike."""
from dataclasses import replace

import pytest

import fancy123
from fancy123.conventions import INSTANTMESH, convention_names, get_convention
from fancy123.registry import PluginError, conventions, get_plugin_manager, reset_plugin_manager
from fancy123.state import InputError
from fancy123.testing import registered_conventions


@pytest.fixture
def fresh_plugins():
    reset_plugin_manager()
    yield get_plugin_manager()
    reset_plugin_manager()


def test_builtin_conventions_register_through_the_hook(fresh_plugins):
    impls = {i.plugin_name for i in fresh_plugins.hook.fancy123_register_conventions.get_hookimpls()}
    assert "fancy123.builtins.conventions" in impls
    assert "instantmesh" in convention_names()  # the core keeps only this one; plugins add theirs
    assert get_convention("instantmesh") is INSTANTMESH


def test_registered_conventions_helper_adds_and_removes(fresh_plugins):
    mine = replace(INSTANTMESH, name="for_a_test")
    with registered_conventions(mine):
        assert get_convention("for_a_test") is mine
    assert "for_a_test" not in convention_names()


def test_a_plugin_adds_its_own_convention_without_touching_core(fresh_plugins):
    mine = replace(INSTANTMESH, name="my_backbone", view_res=256)

    class Plugin:
        @fancy123.hookimpl
        def fancy123_register_conventions(self, register):
            register(mine)

    assert "my_backbone" not in convention_names()
    fresh_plugins.register(Plugin(), name="my-plugin")
    assert get_convention("my_backbone").view_res == 256


def test_clashing_or_wrong_registrations_are_plugin_errors(fresh_plugins):
    class Clash:
        @fancy123.hookimpl
        def fancy123_register_conventions(self, register):
            register(replace(INSTANTMESH, notes="another"))

    fresh_plugins.register(Clash(), name="clash")
    with pytest.raises(PluginError, match="convention 'instantmesh' from plugin .* clashes"):
        conventions()
    fresh_plugins.unregister(name="clash")

    class Wrong:
        @fancy123.hookimpl
        def fancy123_register_conventions(self, register):
            register({"name": "dict"})

    fresh_plugins.register(Wrong(), name="wrong")
    with pytest.raises(PluginError, match="not a Convention"):
        conventions()


def test_unknown_convention_names_the_known_ones(fresh_plugins):
    with pytest.raises(InputError, match="unknown convention 'nope'; known: .*instantmesh"):
        get_convention("nope")
