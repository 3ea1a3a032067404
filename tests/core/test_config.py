"""Compose every config in every group, as users select them."""
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from fancy123.registry import build_registry, config_dirs


def _options(group: str) -> list[str]:
    names = set()
    for d in config_dirs():
        names |= {p.stem for p in (Path(d) / group).glob("*.yaml")}
    return sorted(names)


def _compose(overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        return compose("config", overrides=overrides)


@pytest.mark.parametrize("name", _options("backbone"))
def test_every_backbone_config(name):
    cfg = _compose([f"backbone={name}", "input=x.png"])
    assert cfg.backbone.name == name
    assert name in build_registry().names("backbone")


@pytest.mark.parametrize("name", _options("enhancers"))
def test_every_enhancer_config(name):
    cfg = _compose([f"enhancers=[{name}]"])
    assert list(cfg.enhancers) == [name]
    assert name in build_registry().names("enhancer")


@pytest.mark.parametrize("name", _options("renderer"))
def test_every_renderer_config(name):
    cfg = _compose([f"renderer={name}"])
    assert cfg.renderer.name == name


def test_enhancer_list_order_and_empty():
    cfg = _compose(["enhancers=[appearance,unproject]"])
    assert list(cfg.enhancers) == ["appearance", "unproject"]
    assert not _compose(["enhancers=[]"]).get("enhancers")
    cfg = _compose(["enhancers=[unproject]", "enhancers.unproject.erode_px=5"])
    assert cfg.enhancers.unproject.erode_px == 5


def test_every_group_has_a_config_per_registered_component():
    reg = build_registry()
    assert set(reg.names("backbone")) <= set(_options("backbone"))
    assert set(reg.names("enhancer")) <= set(_options("enhancers"))
    assert set(reg.names("renderer")) <= set(_options("renderer"))
