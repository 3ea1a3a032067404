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
    assert cfg.enhancers.example_sharpen.iterations == 2  # from the plugin's own YAML
    result = run_pipeline(cfg)
    before, after = result.records[0].mesh.vertex_colors, result.state.mesh.vertex_colors
    assert [r.name for r in result.records] == ["backbone", "example_sharpen"]
    assert not torch.allclose(before, after)
    # An unsharp mask raises local contrast: colours spread further from their neighbours' mean.
    from fancy123_example import vertex_neighbour_mean
    faces = result.state.mesh.faces
    assert (after - vertex_neighbour_mean(after, faces)).abs().mean() > \
        (before - vertex_neighbour_mean(before, faces)).abs().mean()
