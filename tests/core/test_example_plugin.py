"""The example third-party plugin, installed as a user would (pip install -e plugins/fancy123-example)."""
import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from fancy123.paths import REPO_ROOT
from fancy123.pipeline import run_pipeline

pytest.importorskip("fancy123_example", reason="pip install -e plugins/fancy123-example")
EX = REPO_ROOT / "examples" / "instantmesh"


def test_example_enhancer_runs_from_its_own_config(tmp_path):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        cfg = compose("config", overrides=[
            "backbone=mesh", f"backbone.mesh={EX / 'meshes' / 'lion.obj'}", f"input={EX / 'input.png'}",
            "input_res=64", "enhancers=[example_sharpen]", "enhancers.example_sharpen.amount=1.0"])
    assert cfg.enhancers.example_sharpen.iterations == 2  # SharpenConfig's default, through the ConfigStore
    result = run_pipeline(cfg)
    before, after = result.history[0].mesh.vertex_colors, result.state.mesh.vertex_colors
    assert [r.name for r in result.history] == ["backbone", "example_sharpen"]
    assert not torch.allclose(before, after)
    # An unsharp mask raises local contrast: colours spread further from their neighbours' mean.
    from fancy123_example import vertex_neighbour_mean
    faces = result.state.mesh.faces
    assert (after - vertex_neighbour_mean(after, faces)).abs().mean() > \
        (before - vertex_neighbour_mean(before, faces)).abs().mean()


def test_example_config_is_checked_and_its_preset_composes():
    from fancy123.config import ConfigError
    from fancy123.pipeline import plan_run
    from fancy123_example import SharpenConfig

    def compose_with(*overrides):
        GlobalHydra.instance().clear()
        with initialize_config_module("fancy123.conf", version_base="1.3"):
            return compose("config", overrides=list(overrides))

    [(name, _, settings)] = plan_run(compose_with("enhancers=[example_sharpen_strong]")).enhancers
    assert name == "example_sharpen" and settings == SharpenConfig(amount=1.5, iterations=3)
    with pytest.raises(ConfigError, match="^enhancers.example_sharpen.amount=9.0: must be a finite number >= 0 and <= 4$"):
        plan_run(compose_with("enhancers=[example_sharpen]", "enhancers.example_sharpen.amount=9.0"))


def test_listing_the_example_plugin_does_not_load_torch():
    """docs/plugins.md: the registry imports plugin modules at start; the example keeps torch out."""
    import os
    import subprocess
    import sys
    code = "import sys; from fancy123.registry import build_registry; build_registry(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "FANCY123_PLUGINS": "example"})
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stderr
