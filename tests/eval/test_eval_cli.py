"""fancy123-eval end to end on 2 real objects at low resolution."""
import csv
import json
import math
import os
import shutil
import subprocess
import sys

import pytest

from fancy123.paths import EXAMPLE_OBJECT

pytestmark = pytest.mark.slow  # every test here runs fancy123-eval in a subprocess

FAST = ["eval=fast", "eval.res=64", "eval.samples=5000", "input_res=128", "backbone.view_res=96",
        "backbone.remesh_faces=4000", "progress=false"]


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    """Two objects: the bundled scan, and a second one from shared/gso when present, else a
    rotated copy of the bundled one (so the test needs nothing outside the repo)."""
    root = tmp_path_factory.mktemp("data")
    shutil.copytree(EXAMPLE_OBJECT, root / "lion")
    from fancy123.paths import gso_root
    other = gso_root() / "Cole_Hardware_Mug_Classic_Blue" if gso_root() else None
    if other is not None and other.exists():
        shutil.copytree(other, root / "mug")
    else:
        shutil.copytree(EXAMPLE_OBJECT, root / "lion_copy")
    return root


def _eval(run, root, *extra):
    return subprocess.run([sys.executable, "-m", "fancy123.eval.cli", f"data.root={root}", f"hydra.run.dir={run}",
                           *FAST, *extra], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "HYDRA_FULL_ERROR": "1"})


def test_eval_end_to_end_and_resume(tmp_path, data_root, weights_dir):
    run = tmp_path / "run"
    out = _eval(run, data_root, "enhancers=[unproject]")
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["objects"] == 2 and list(summary["stages"]) == ["backbone", "unproject"]
    for stage in summary["stages"].values():
        for key in ("psnr", "ssim", "lpips", "cd", "fscore", "normal_err", "input_iou", "input_psnr", "seconds"):
            assert key in stage and math.isfinite(stage[key]), key
    assert "mv_disagreement" in summary["stages"]["unproject"]
    rows = list(csv.DictReader(open(run / "per_object.csv")))
    assert len(rows) == 4 and {"object", "stage", "psnr", "normal_err", "seconds", "faces"} <= set(rows[0])
    assert (run / "summary.md").read_text().count("|") > 10 and (run / "grid.png").exists()
    # Re-running with the same config reuses results; a changed config recomputes.
    stamp = {p: p.stat().st_mtime for p in run.glob("objects/*/result.json")}
    assert _eval(run, data_root, "enhancers=[unproject]").returncode == 0
    assert stamp == {p: p.stat().st_mtime for p in run.glob("objects/*/result.json")}
    assert _eval(run, data_root, "enhancers=[unproject]", "backbone.mv_warp_px=1").returncode == 0
    assert all(p.stat().st_mtime > stamp[p] for p in stamp)


def test_eval_joblib_multirun_and_shards(tmp_path, data_root, weights_dir):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="pip install hydra-joblib-launcher")
    sweep = tmp_path / "sweep"
    out = subprocess.run([sys.executable, "-m", "fancy123.eval.cli", "-m", "hydra/launcher=joblib",
                          "hydra.launcher.n_jobs=2", f"data.root={data_root}", f"hydra.sweep.dir={sweep}",
                          "enhancers=[]", "data.num_shards=2", "data.shard=0,1", "eval.metrics=[psnr]", *FAST],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    summaries = [json.loads(p.read_text()) for p in sweep.glob("*/summary.json")]
    assert len(summaries) == 2 and all(s["objects"] == 1 for s in summaries)


def test_eval_needs_a_data_root(tmp_path):
    out = subprocess.run([sys.executable, "-m", "fancy123.eval.cli", "data.root=null", f"hydra.run.dir={tmp_path}"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "data.root" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("override,message", [("eval.res=8", "eval.res=8: must be an integer >= 16"),
                                              ("eval.metrics=[psnr,nope]", "eval.metrics: unknown metric 'nope'"),
                                              ("enhancers.unproject.erode_px=-1", "enhancers.unproject.erode_px=-1")])
def test_eval_bad_setting_is_one_line_before_any_object(tmp_path, data_root, override, message):
    out = subprocess.run([sys.executable, "-m", "fancy123.eval.cli", f"data.root={data_root}",
                          f"hydra.run.dir={tmp_path}", override], capture_output=True, text=True, timeout=120,
                         env={k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"})
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"fancy123-eval: error: {message}"), lines
    assert not (tmp_path / "objects").exists()
