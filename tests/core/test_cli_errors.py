"""Bad input through the real CLI: non-zero exit, one error line, no traceback, no mesh."""
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image


def _run(tmp_path, *overrides, verbose=False):
    args = [sys.executable, "-m", "fancy123.cli", f"hydra.run.dir={tmp_path / 'run'}", *overrides]
    if verbose:
        args.append("hydra.verbose=true")
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)


@pytest.fixture()
def image(tmp_path):
    rgba = np.zeros((64, 64, 4), np.uint8)
    rgba[16:48, 16:48] = 200
    Image.fromarray(rgba).save(tmp_path / "in.png")
    return tmp_path / "in.png"


def _assert_clean_failure(out, tmp_path, *words):
    assert out.returncode != 0
    assert "Traceback" not in out.stderr + out.stdout
    lines = [ln for ln in out.stderr.splitlines() if "error" in ln.lower()]
    assert len(lines) >= 1 and all(w in lines[0] for w in words), out.stderr
    assert not list((tmp_path / "run").rglob("*.glb"))


def test_corrupt_mesh(tmp_path, image):
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0\nf 1 2 7\nthis is not obj\n")
    out = _run(tmp_path, "backbone=mesh", f"backbone.mesh={tmp_path / 'bad.obj'}", f"input={image}",
               "enhancers=[]")
    _assert_clean_failure(out, tmp_path, "bad.obj")


def test_missing_mesh(tmp_path, image):
    out = _run(tmp_path, "backbone=mesh", f"backbone.mesh={tmp_path / 'nope.glb'}", f"input={image}", "enhancers=[]")
    _assert_clean_failure(out, tmp_path, "nope.glb", "not found")


def test_wrong_grid_size(tmp_path, image):
    import trimesh
    trimesh.creation.icosphere().export(tmp_path / "ok.obj")
    Image.fromarray(np.full((500, 640, 3), 255, np.uint8)).save(tmp_path / "grid.png")
    out = _run(tmp_path, "backbone=mesh", f"backbone.mesh={tmp_path / 'ok.obj'}", f"backbone.views={tmp_path / 'grid.png'}",
               f"input={image}", "enhancers=[]")
    _assert_clean_failure(out, tmp_path, "grid.png", "960 high")


@pytest.mark.parametrize("override,kind", [("enhancers=[unproject,no_such_thing]", "enhancer"),
                                           ("backbone=no_such_thing", "backbone"),
                                           ("renderer=no_such_thing", "renderer")])
def test_unknown_component_is_one_line(tmp_path, override, kind):
    out = _run(tmp_path, override)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"unknown {kind} 'no_such_thing'" in lines[0]


def test_verbose_shows_traceback(tmp_path, image):
    out = _run(tmp_path, "backbone=mesh", f"backbone.mesh={tmp_path / 'nope.glb'}", f"input={image}", "enhancers=[]",
               verbose=True)
    assert out.returncode != 0 and "Traceback" in out.stderr


def test_never_overwrites_an_input_mesh(tmp_path, image):
    import trimesh
    run = tmp_path / "run"
    run.mkdir()
    trimesh.creation.icosphere().export(run / "mesh.glb")
    before = (run / "mesh.glb").read_bytes()
    out = _run(tmp_path, "backbone=mesh", f"backbone.mesh={run / 'mesh.glb'}", f"backbone.frame=project",
               f"input={image}", "enhancers=[]", "output.stages=false", "output.report=false")
    assert out.returncode != 0 and "refusing to overwrite" in out.stderr
    assert (run / "mesh.glb").read_bytes() == before


SMALL = ["backbone.remesh_faces=2000", "backbone.view_res=64", "input_res=64", "progress=false"]


@pytest.mark.parametrize("override,words", [
    ("enhancers.appearance.iterations=-5", ["enhancers.appearance.iterations=-5: must be an integer >= 0"]),
    ("enhancers.appearance.grid=abc", ["enhancers.appearance.grid=abc: must be an integer >= 2"]),
    ("enhancers.appearance.lr=inf", ["enhancers.appearance.lr=inf: must be a finite number > 0"]),
    ("enhancers.appearance.gird=3", ["enhancers.appearance.gird: unknown setting; enhancers.appearance has", "grid"]),
    ("enhancers.appearance.grid=[1", ["enhancers.appearance.grid=[1"]),
    ("device=tpu", ["device=tpu: must be one of auto, cpu, cuda, cuda:N"]),
    ("output.report_res=0", ["output.report_res=0: must be an integer >= 16"]),
    ("backbone.mv_warp_px=-1", ["backbone.mv_warp_px=-1: must be a finite number >= 0"]),
])
def test_bad_setting_is_one_line_and_stops_before_the_backbone(tmp_path, override, words):
    out = _run(tmp_path, *SMALL, override)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fancy123: error: ") and all(w in lines[0] for w in words), lines
    run = tmp_path / "run"
    assert not (run / "stages" / "00_backbone.glb").exists() and not (run / "mesh.glb").exists()
    assert not (run / "config.resolved.yaml").exists()


@pytest.mark.slow
def test_every_job_of_a_multirun_is_checked(tmp_path):
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", "-m", f"hydra.sweep.dir={tmp_path / 'sweep'}",
                          *SMALL, "enhancers=[unproject]", "enhancers.unproject.erode_px=-1,-2"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "enhancers.unproject.erode_px=-1: must be an integer >= 0" in out.stderr
    assert "Traceback" not in out.stderr and not list((tmp_path / "sweep").rglob("*.glb"))
