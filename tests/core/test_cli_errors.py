"""The CLI's error reporting beyond single bad inputs (those are tests/core/test_bad_input.py):
the traceback on request, and every job of a multirun checked before any runs."""
import os
import subprocess
import sys

import pytest

SMALL = {"backbone.remesh_faces": "2000", "backbone.view_res": "64", "input_res": "64", "progress": "false"}


def test_verbose_shows_traceback(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", f"hydra.run.dir={tmp_path / 'run'}", "backbone=mesh",
                          f"backbone.mesh={tmp_path / 'nope.glb'}", "enhancers=[]", "hydra.verbose=true"],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode != 0 and "Traceback" in out.stderr and "nope.glb" in out.stderr


@pytest.mark.slow
def test_every_job_of_a_multirun_is_checked(tmp_path):
    small = [f"{k}={v}" for k, v in SMALL.items()]
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", "-m", f"hydra.sweep.dir={tmp_path / 'sweep'}",
                          *small, "enhancers=[unproject]", "enhancers.unproject.erode_px=-1,-2"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "enhancers.unproject.erode_px=-1: must be an integer >= 0" in out.stderr
    assert "Traceback" not in out.stderr and not list((tmp_path / "sweep").rglob("*.glb"))
    # a bad value in a later job stops the sweep before the first job computes anything
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", "-m", f"hydra.sweep.dir={tmp_path / 'sweep2'}",
                          *small, "enhancers=[unproject]", "enhancers.unproject.erode_px=1,-2"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "multirun job 1 (" in out.stderr, out.stderr
    assert "enhancers.unproject.erode_px=-2: must be an integer >= 0" in out.stderr
    assert not list((tmp_path / "sweep2").rglob("*.glb")) and not list((tmp_path / "sweep2").rglob("cli.log"))
