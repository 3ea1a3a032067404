"""Typed configs: every component's config composes and validates; bad values are one line."""
from dataclasses import dataclass

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

import fancy123
from fancy123.config import ConfigError, defaults, documented, param, section, validate
from fancy123.eval.runner import check_settings
from fancy123.paths import REPO_ROOT
from fancy123.pipeline import plan_run
from fancy123.registry import GROUPS, build_registry, get_plugin_manager

LION = REPO_ROOT / "examples" / "instantmesh"
# What a backbone needs besides its defaults to be runnable (required settings).
REQUIRED = {"mesh": [f"backbone.mesh={LION / 'meshes' / 'lion.obj'}", f"input={LION / 'input.png'}"]}


def _compose(overrides, name="config"):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        return compose(name, overrides=overrides)


def _names(kind):
    return build_registry().names(kind)


@pytest.mark.parametrize("name", _names("backbone"))
def test_every_backbone_config_composes_and_validates(name):
    # enhancers=[]: the default list needs MV images, which backbones without them refuse
    # before they run (tests/core/test_registry.py)
    cfg = _compose([f"backbone={name}", "enhancers=[]", *REQUIRED.get(name, [])])
    plan = plan_run(cfg)
    comp, settings = plan.backbone
    assert cfg.backbone.name == name and comp.name == name
    if comp.config is not None:
        assert isinstance(settings, comp.config)


@pytest.mark.parametrize("name", _names("enhancer"))
def test_every_enhancer_config_composes_and_validates(name):
    cfg = _compose([f"enhancers=[{name}]"])
    [(got, comp, settings)] = plan_run(cfg).enhancers
    assert got == name and list(cfg.enhancers) == [name]
    if comp.config is not None:
        assert settings == comp.config()  # the composed defaults are the dataclass defaults


@pytest.mark.parametrize("name", _names("renderer"))
def test_every_renderer_config_composes_and_validates(name):
    cfg = _compose([f"renderer={name}"])
    comp, settings = plan_run(cfg).renderer
    assert cfg.renderer.name == name == comp.name


@pytest.mark.parametrize("preset", ["default", "fast"])
def test_eval_config_composes_the_run_config(preset):
    cfg = _compose([f"eval={preset}"], "eval_config")
    protocol, data = check_settings(cfg, build_registry())
    run = _compose(["enhancers=[unproject]"])
    # evaluation's own defaults, the rest exactly the run config
    assert list(cfg.enhancers) == ["unproject"] and not cfg.output.stages and not cfg.output.report
    for key in ("backbone", "renderer", "input", "input_res", "device", "seed", "progress"):
        assert cfg[key] == run[key], key
    assert cfg.enhancers.unproject == run.enhancers.unproject
    assert protocol.res == (128 if preset == "fast" else 512) and protocol.elevations == [0.0, 15.0, 30.0]
    assert data.shard == 0 and data.num_shards == 1


def test_top_level_keys_follow_into_components():
    cfg = _compose(["seed=7", "input_res=128"])
    settings = plan_run(cfg).backbone[1]
    assert settings.seed == 7 and settings.input_res == 128
    assert plan_run(_compose(["seed=7", "backbone.seed=3"])).backbone[1].seed == 3


def test_enhancer_list_order_and_empty():
    cfg = _compose(["enhancers=[appearance,unproject]"])
    assert [n for n, _, _ in plan_run(cfg).enhancers] == ["appearance", "unproject"]
    assert not plan_run(_compose(["enhancers=[]"])).enhancers
    cfg = _compose(["enhancers=[unproject]", "enhancers.unproject.erode_px=5"])
    assert plan_run(cfg).enhancers[0][2].erode_px == 5


@pytest.mark.parametrize("override,message", [
    ("enhancers.appearance.grid=abc", "enhancers.appearance.grid=abc: must be an integer >= 2"),
    ("enhancers.appearance.lr=inf", "enhancers.appearance.lr=inf: must be a finite number > 0"),
    ("enhancers.appearance.opt_res=-1", "enhancers.appearance.opt_res=-1: must be an integer >= 0"),
    ("enhancers.appearance.iterations=2.5", "enhancers.appearance.iterations=2.5: must be an integer >= 0"),
    ("enhancers.appearance.w_rgb=nan", "enhancers.appearance.w_rgb=nan: must be a finite number >= 0"),
    ("enhancers.fidelity.unproject_input=maybe", "enhancers.fidelity.unproject_input=maybe: must be true or false"),
    ("output.report_res=8", "output.report_res=8: must be an integer >= 16"),
    ("input_res=0", "input_res=0: must be an integer >= 16"),
    ("seed=-1", "seed=-1: must be an integer >= 0"),
    ("device=gpu", "device=gpu: must be one of auto, cpu, cuda, cuda:N"),
    ("input_background_removal=magic", "input_background_removal=magic: must be one of rembg (or null)"),
    ("backbone.distort=0.5", "backbone.distort=0.5: must be a finite number >= 0 and < 0.5"),
    ("backbone.convention=nope", "backbone.convention=nope: must be one of"),
    ("+enhancers.unproject.gird=3", "enhancers.unproject.gird: unknown setting; enhancers.unproject has"),
    ("+foo=1", "foo: unknown setting; the config has backbone, device, enhancers"),
])
def test_bad_values_are_one_line_naming_the_key(override, message):
    with pytest.raises(ConfigError) as err:
        plan_run(_compose([override]))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize("override,message", [
    ("eval.res=8", "eval.res=8: must be an integer >= 16"),
    ("eval.elevations=[0,100]", "eval.elevations=[0, 100]: must be a list of finite numbers >= -90 and <= 90"),
    ("eval.metrics=[psnr,nope]", "eval.metrics: unknown metric 'nope'"),
    ("data.num_shards=0", "data.num_shards=0: must be an integer >= 1"),
    ("data.shard=2", "data.shard=2: must be < data.num_shards=1"),
])
def test_bad_eval_values_are_one_line(override, message):
    with pytest.raises(ConfigError, match="^" + message.replace("[", r"\[").replace("]", r"\]")):
        check_settings(_compose([override], "eval_config"), build_registry())


def test_required_setting_is_named():
    with pytest.raises(ConfigError, match=r"^backbone.mesh: not set; give backbone.mesh=<a string"):
        plan_run(_compose(["backbone=mesh"]))


@dataclass
class _Inner:
    k: int = param(3, "inner", ge=1)


@dataclass
class _Demo:
    ratio: float = param(0.5, "a ratio", ge=0, le=1)
    mode: str = param("a", "a choice", choices=["a", "b"])
    sizes: list[int] = param([1, 2], "sizes", gt=0)
    path: str | None = param(None, "optional path")
    seed: int = param(0, "follows the top-level seed", follows="${seed}")
    inner: _Inner = section(_Inner, "a nested section")


def test_validate_checks_types_ranges_and_sections():
    assert validate({"ratio": 1, "sizes": [3], "inner": {"k": 2}}, _Demo, "x") == \
        _Demo(ratio=1.0, sizes=[3], inner=_Inner(k=2))
    assert isinstance(validate({"ratio": 1}, _Demo, "x").ratio, float)  # ints widen to floats
    assert validate({"path": 0}, _Demo, "x").path == "0"  # sample=0: Hydra reads a number
    for values, message in (({"ratio": True}, "x.ratio=True: must be a finite number >= 0 and <= 1"),
                            ({"mode": "c"}, "x.mode=c: must be one of a, b"),
                            ({"sizes": [1, 0]}, r"x.sizes=\[1, 0\]: must be a list of integers > 0"),
                            ({"sizes": 3}, "x.sizes=3: must be a list of integers > 0"),
                            ({"path": 2.5}, "x.path=2.5: must be a string \\(or null\\)"),
                            ({"inner": {"k": 0}}, "x.inner.k=0: must be an integer >= 1"),
                            ({"inner": {"j": 0}}, "x.inner.j: unknown setting; x.inner has k")):
        with pytest.raises(ConfigError, match="^" + message):
            validate(values, _Demo, "x")


def test_defaults_and_docs_come_from_the_dataclass():
    assert defaults(_Demo) == {"ratio": 0.5, "mode": "a", "sizes": [1, 2], "path": None, "seed": "${seed}",
                               "inner": {"k": 3}}
    rows = {name: (default, accepts) for name, default, accepts, _ in documented(_Demo)}
    assert rows["inner.k"] == (3, "an integer >= 1") and rows["seed"][0] == "${seed}"
    assert rows["sizes"] == ([1, 2], "a list of integers > 0")


def test_a_runtime_plugin_config_composes_and_validates():
    @dataclass
    class LevelsConfig:
        levels: int = param(2, "levels", ge=1)

    class Plugin:
        @fancy123.hookimpl
        def fancy123_register_enhancers(self, register):
            register("levels_demo", lambda state, cfg, ctx: state, "test", config=LevelsConfig)

    pm = get_plugin_manager()
    plugin = Plugin()
    pm.register(plugin, name="levels-plugin")
    try:
        assert GROUPS["enhancer"] == "enhancers"
        cfg = _compose(["enhancers=[levels_demo]", "enhancers.levels_demo.levels=4"])
        assert plan_run(cfg).enhancers[0][2] == LevelsConfig(levels=4)
        with pytest.raises(ConfigError, match="^enhancers.levels_demo.levels=0: must be an integer >= 1$"):
            plan_run(_compose(["enhancers=[levels_demo]", "enhancers.levels_demo.levels=0"]))
    finally:
        pm.unregister(plugin)


def test_a_component_without_config_class_gets_its_node():
    from omegaconf import DictConfig

    class Plugin:
        @fancy123.hookimpl
        def fancy123_register_enhancers(self, register):
            register("untyped_demo", lambda state, cfg, ctx: state, "test")

    pm = get_plugin_manager()
    plugin = Plugin()
    pm.register(plugin, name="untyped-plugin")
    try:
        cfg = _compose(["enhancers=[]", "+enhancers.untyped_demo.anything=abc"])
        [(name, comp, settings)] = plan_run(cfg).enhancers
        assert name == "untyped_demo" and comp.config is None
        assert isinstance(settings, DictConfig) and settings.anything == "abc"  # passed on unchecked, as composed
    finally:
        pm.unregister(plugin)
