"""fancy123.run: the same config and the same result as the CLI, from Python."""
import subprocess
import sys

import pytest

import fancy123
from fancy123.api import compose, override_value
from fancy123.components import RunResult
from fancy123.config import ConfigError

SMALL = {"backbone.remesh_faces": 2000, "backbone.view_res": 64, "input_res": 64, "progress": False}


def test_import_is_light_and_changes_no_setting():
    code = ("import os, sys; before = dict(os.environ); import fancy123; "
            "print(callable(fancy123.run), [m for m in ('torch', 'hydra', 'fancy123.api') if m in sys.modules], "
            "dict(os.environ) == before)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["True", "[]", "True"], out.stderr


def test_run_in_memory_returns_the_final_state_and_history():
    result = fancy123.run("simulated", ["unproject"], **SMALL, seed=1)
    assert isinstance(result, RunResult) and result.run_dir is None
    assert [r.name for r in result.history] == ["backbone", "unproject"]
    assert result.state.mesh.vertex_colors is not None and "mv_disagreement" in result.history[1].info
    assert result.ground_truth is not None and "input_camera" in result.eval_info  # evaluation only
    again = fancy123.run("simulated", ["unproject"], **SMALL, seed=2)
    assert not (again.state.mesh.vertices == result.state.mesh.vertices).all()  # the seed reached the backbone


@pytest.mark.slow
def test_run_writes_what_the_cli_writes(tmp_path):
    api = fancy123.run(enhancers=["unproject"], out_dir=tmp_path / "api", output={"report": False}, **SMALL)
    assert api.run_dir == tmp_path / "api"
    cli = subprocess.run([sys.executable, "-m", "fancy123.cli", f"hydra.run.dir={tmp_path / 'cli'}", "enhancers=[unproject]",
                          "output.report=false", *(f"{k}={str(v).lower()}" for k, v in SMALL.items())],
                         capture_output=True, text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr[-2000:]
    for name in ("mesh.glb", "stages/00_backbone.glb", "stages/01_unproject.glb", "config.resolved.yaml"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert not (tmp_path / "api" / "report.png").exists()


@pytest.mark.parametrize("settings,message", [
    ({"enhancers.appearance.grid": "abc"}, "enhancers.appearance.grid=abc: must be an integer >= 2"),
    ({"enhancers.appearance.lr": float("inf")}, "enhancers.appearance.lr=inf: must be a finite number > 0"),
    ({"enhancers.appearance.gird": 3}, "enhancers.appearance.gird: unknown setting; enhancers.appearance has"),
    ({"device": "tpu"}, "device=tpu: must be one of auto, cpu, cuda, cuda:N"),
])
def test_bad_settings_raise_one_line_before_anything_runs(tmp_path, settings, message):
    with pytest.raises(ConfigError) as err:
        fancy123.run(enhancers=["appearance"], out_dir=tmp_path, **settings)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
    assert not list(tmp_path.rglob("*.glb"))


def test_unknown_component_and_string_enhancers_are_errors():
    with pytest.raises(ConfigError, match="unknown enhancer 'nope'"):
        compose(enhancers=["nope"])
    with pytest.raises(ConfigError, match=r"must be a list of names, e.g. \['unproject'\]"):
        compose(enhancers="unproject")


@pytest.mark.parametrize("value", ["a b,c=d.png", "it's [odd] {x: 1}", "back\\slash", "trailing\\", "a\\'b", "", "null", 0.1, 1e-30, -3,
                                   True, None, [1, 2.5, "x y"]])
def test_values_reach_the_config_unchanged(value):
    cfg = compose(**{"+extra": value})
    assert cfg.extra == value if not isinstance(value, list) else list(cfg.extra) == value
    assert override_value(value)  # every value has a spelling in Hydra's override grammar


def test_compose_leaves_a_callers_hydra_as_it_was():
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        assert compose(seed=3).seed == 3
        assert GlobalHydra.instance().is_initialized()  # the caller's Hydra is still there
        from hydra import compose as hydra_compose
        assert hydra_compose("config").seed == 0
    assert not GlobalHydra.instance().is_initialized()
    assert compose(seed=4).seed == 4 and not GlobalHydra.instance().is_initialized()


def test_run_refuses_an_out_dir_that_is_a_file_in_one_line(tmp_path):
    from fancy123.errors import InputError
    (tmp_path / "out").write_text("a file")
    with pytest.raises(InputError, match=r"^out_dir=.*out: is a file, not a directory; choose another out_dir$"):
        fancy123.run(enhancers=[], out_dir=tmp_path / "out", device="cpu")
    assert (tmp_path / "out").read_text() == "a file"
