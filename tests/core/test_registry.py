import json
import os
import subprocess
import sys

import pytest

import fancy123
from fancy123.registry import (KINDS, Component, PluginError, Registry, build_registry, get_plugin_manager,
                               reset_plugin_manager)


def test_builtins_register_through_hooks():
    reg = build_registry()
    assert {"mesh", "simulated"} <= set(reg.names("backbone"))
    assert {"unproject", "appearance"} <= set(reg.names("enhancer"))
    assert "torch" in reg.names("renderer")
    assert {"psnr", "ssim", "lpips", "cd", "fscore"} <= set(reg.names("metric"))
    for comp in reg.all():
        assert comp.kind in KINDS
        assert comp.plugin.startswith("fancy123.builtins") or comp.source == "entry-point"


def test_duplicate_names_are_rejected():
    reg = Registry()
    reg.add(Component("x", "enhancer", object(), "a", "builtin"))
    with pytest.raises(PluginError, match="clashes"):
        reg.add(Component("x", "enhancer", object(), "b", "entry-point"))
    reg.add(Component("x", "backbone", object(), "b", "entry-point"))  # other kinds may share names


def test_runtime_plugin_registration_and_clash():
    pm = get_plugin_manager()

    class Mine:
        @fancy123.hookimpl
        def fancy123_register_enhancers(self, register):
            register("mine", lambda state, cfg, ctx: state)

    class Clash:
        @fancy123.hookimpl
        def fancy123_register_enhancers(self, register):
            register("unproject", lambda state, cfg, ctx: state)

    plugin = Mine()
    pm.register(plugin, name="mine-plugin")
    try:
        comp = build_registry(pm).get("enhancer", "mine")
        assert comp.plugin == "mine-plugin" and comp.source == "runtime"
    finally:
        pm.unregister(plugin)
    clash = Clash()
    pm.register(clash, name="clash-plugin")
    try:
        with pytest.raises(PluginError, match="unproject"):
            build_registry(pm)
    finally:
        pm.unregister(clash)


def test_unknown_component_error_lists_known():
    with pytest.raises(PluginError, match="registered: .*unproject"):
        build_registry().get("enhancer", "nope")


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "fancy123.cli", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=120)


def test_plugins_json_lists_every_component():
    out = _cli("plugins", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert all(set(r) == {"name", "kind", "plugin", "source"} for r in rows)
    names = {(r["kind"], r["name"]) for r in rows}
    assert ("enhancer", "appearance") in names and ("backbone", "mesh") in names
    text = _cli("plugins")
    lines = text.stdout.strip().splitlines()
    assert text.returncode == 0 and len([ln for ln in lines if not ln.startswith(" ")]) == len(rows)
    assert "    needs: views" in lines  # appearance's, under its row


def test_example_plugin_found_by_entry_point_and_filtered():
    pytest.importorskip("fancy123_example", reason="pip install -e plugins/fancy123-example")
    rows = json.loads(_cli("plugins", "--json").stdout)
    ex = [r for r in rows if r["name"] == "example_sharpen"]
    assert ex == [{"name": "example_sharpen", "kind": "enhancer", "plugin": "example", "source": "entry-point"}]
    rows = json.loads(_cli("plugins", "--json", env={"FANCY123_PLUGINS": ""}).stdout)
    assert not [r for r in rows if r["source"] == "entry-point"]
    rows = json.loads(_cli("plugins", "--json", env={"FANCY123_PLUGINS": "example"}).stdout)
    assert [r for r in rows if r["name"] == "example_sharpen"]
    reset_plugin_manager()


def test_plugins_settings_lists_each_setting_with_its_range():
    out = _cli("plugins", "--settings")
    assert out.returncode == 0, out.stderr
    assert "    grid = 20  (an integer >= 2)" in out.stdout  # appearance
    assert '    frame = "convention"  (one of convention, project)' in out.stdout  # mesh backbone
    assert "    input_res = 512  (an integer >= 16)" in out.stdout  # the top level's
    rows = json.loads(_cli("plugins", "--json", "--settings").stdout)
    assert rows[0]["kind"] == "run" and {"key": "seed", "default": 0, "accepts": "an integer >= 0",
                                         "doc": rows[0]["settings"][5]["doc"]} in rows[0]["settings"]
    grid = [s for r in rows if r["name"] == "appearance" for s in r["settings"] if s["key"] == "grid"]
    assert grid and grid[0]["default"] == 20


def test_enhancer_needing_views_is_refused_before_the_backbone_runs(tmp_path):
    from fancy123.api import compose
    from fancy123.pipeline import plan_run
    from fancy123.state import InputError

    cfg = compose("mesh", ["appearance"], **{"backbone.mesh": "m.obj", "input": "in.png"})
    with pytest.raises(InputError, match=r"'appearance' needs multiview \(MV\) images.*'mesh'"):
        plan_run(cfg)
    cfg = compose("mesh", ["fidelity"], **{"backbone.mesh": "m.obj", "input": "in.png"})
    plan_run(cfg)  # fidelity needs no MV images
    cfg = compose("simulated", ["unproject", "appearance"])
    plan_run(cfg)


def test_a_backbone_refuses_an_enhancer_with_its_reason():
    from fancy123.api import compose
    from fancy123.pipeline import plan_run
    from fancy123.state import InputError

    pm = get_plugin_manager()

    class Refusing:
        @fancy123.hookimpl
        def fancy123_register_backbones(self, register):
            register("refusing", lambda cfg, ctx: None, provides={"views", "normals"},
                     refuses={"unproject": "its views are already baked into the texture"})

    plugin = Refusing()
    pm.register(plugin, name="refusing-plugin")
    try:
        reg = build_registry(pm)
        from omegaconf import OmegaConf
        cfg = compose("simulated", ["unproject"])
        cfg.backbone = OmegaConf.create({"name": "refusing"})
        with pytest.raises(InputError, match="'unproject' does not apply to backbone 'refusing': its views"):
            plan_run(cfg, reg)
        with pytest.raises(PluginError, match="unknown state part 'mesh'"):
            Registry_ = Registry()
            from fancy123.registry import Register
            Register(Registry_, "backbone", "p", "runtime")("x", object(), provides={"mesh"})
    finally:
        pm.unregister(plugin)
