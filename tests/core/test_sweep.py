"""comparison.png of a multirun (fancy123.sweep): every job's final column of its report beside
the input, labelled by the swept settings; built from real runs' reports, and end to end through
Hydra's callback."""
import logging
import subprocess
import sys
import time

import numpy as np
import pytest
from omegaconf import OmegaConf
from PIL import Image

import fancy123
from fancy123.report import report_layout
from fancy123.sweep import SweepComparison, _wrap, job_dirs, make_comparison, swept_labels, write_comparison

SMALL = {"backbone.remesh_faces": 2000, "backbone.view_res": 64, "input_res": 64, "progress": False}
RES = 160  # wide enough that the row names stay inside the input column


def _job(sweep, num, enhancers, overrides, **settings):
    """A run into ``sweep/num`` with the ``.hydra/overrides.yaml`` Hydra writes for a job."""
    run = fancy123.run("simulated", enhancers, out_dir=sweep / str(num), **SMALL, **settings,
                       output={"report_res": RES, "turntable": False})
    (run.run_dir / ".hydra").mkdir()
    OmegaConf.save(OmegaConf.create(overrides), run.run_dir / ".hydra" / "overrides.yaml")
    return run.run_dir


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    _job(root, 0, [], ["enhancers=[]", "seed=0"])
    _job(root, 1, ["unproject"], ["enhancers=[unproject]", "seed=0"])
    return root


def test_labels_are_the_settings_that_differ():
    assert swept_labels([["a=1", "b=2"], ["a=3", "b=2"]]) == [["a=1"], ["a=3"]]
    assert swept_labels([["a=1", "b=2"]]) == [["a=1", "b=2"]]
    assert swept_labels([["a=1"], ["a=1"]]) == [[], []]
    # each setting on its own lines, its value never cut off
    assert _wrap(["enhancers.appearance.grid=10"], 16) == ["enhancers.appear", "ance.grid=10"]
    assert _wrap(["unproject (2k f, 0.5s)", "seed=5"], 16) == ["unproject (2k f,", "0.5s)", "seed=5"]


def test_each_job_gives_its_final_column_under_its_swept_value(sweep):
    jobs = job_dirs(sweep)
    assert [j.name for j in jobs] == ["0", "1"]
    image = make_comparison(jobs)
    reports = [Image.open(j / "report.png").convert("RGB") for j in jobs]
    layouts = [report_layout(Image.open(j / "report.png")) for j in jobs]
    assert layouts[1]["columns"][-1].startswith("unproject") and layouts[0]["columns"][-1].startswith("backbone")
    rows = len(layouts[0]["rows"])
    assert image.size == (3 * RES, image.size[1]) and image.size[1] - rows * RES > 0
    got = np.asarray(image.convert("RGB"))[-rows * RES:]
    for col, (rep, lay) in enumerate(zip(reports, layouts), start=1):
        last = len(lay["columns"]) - 1
        want = np.asarray(rep)[lay["top"]: lay["top"] + rows * RES, last * RES:(last + 1) * RES]
        assert np.array_equal(got[:, col * RES:(col + 1) * RES], want)
    want_input = np.asarray(reports[0])[layouts[0]["top"]: layouts[0]["top"] + rows * RES, :RES]
    assert np.array_equal(got[:, :RES], want_input)


def test_different_inputs_give_each_job_its_input_column(tmp_path):
    _job(tmp_path, 0, [], ["backbone.input_elevation=0"], **{"backbone.input_elevation": 0})
    _job(tmp_path, 1, [], ["backbone.input_elevation=30"], **{"backbone.input_elevation": 30})
    image = make_comparison(job_dirs(tmp_path))
    assert image.size[0] == 4 * RES  # input, result, input, result


def test_what_cannot_be_compared_is_said_and_never_fails_the_sweep(tmp_path, sweep, caplog):
    assert write_comparison(tmp_path) is None  # no job has a report
    (tmp_path / "0").mkdir()
    Image.new("RGB", (8, 8)).save(tmp_path / "0" / "report.png")  # no layout: another program's PNG
    with pytest.raises(ValueError, match="no job has a report.png with its layout"):
        make_comparison(job_dirs(tmp_path))
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    with caplog.at_level(logging.WARNING):
        SweepComparison().on_multirun_end(config)
    assert "comparison.png not written" in caplog.text and not (tmp_path / "comparison.png").exists()
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(sweep)}}})
    SweepComparison().on_multirun_end(config)
    assert Image.open(sweep / "comparison.png").size[0] == 3 * RES
    # a later sweep into the same folder compares its own jobs only
    assert job_dirs(sweep, since=time.time() + 60) == [] and len(job_dirs(sweep, since=0)) == 2


def test_a_comparison_not_ours_is_never_replaced_and_ours_goes_when_a_sweep_starts(tmp_path, sweep):
    foreign = tmp_path / "comparison.png"
    for name in ("0", "1"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "report.png").write_bytes((sweep / name / "report.png").read_bytes())
    Image.new("RGB", (8, 8), "red").save(foreign)
    before = foreign.read_bytes()
    with pytest.raises(ValueError, match="not written by fancy123"):
        write_comparison(tmp_path)
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}})
    SweepComparison().on_multirun_start(config)
    assert foreign.read_bytes() == before  # the user's file stays
    foreign.unlink()
    assert write_comparison(tmp_path) == foreign
    SweepComparison().on_multirun_start(config)  # ours, from the previous sweep: stale now
    assert not foreign.exists()


@pytest.mark.slow
def test_a_multirun_writes_its_comparison(tmp_path):
    args = [f"{k}={str(v).lower()}" for k, v in SMALL.items()]
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", "-m", f"hydra.sweep.dir={tmp_path}", "enhancers=[],[unproject]",
                          f"output.report_res={RES}", "output.turntable=false", *args],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    image = Image.open(tmp_path / "comparison.png")
    assert image.size[0] == 3 * RES
    assert "comparison of 2 jobs" in out.stdout + out.stderr
    # the same folder again, without reports: the old comparison goes, and the log says why
    again = subprocess.run([sys.executable, "-m", "fancy123.cli", "-m", f"hydra.sweep.dir={tmp_path}", "seed=1,2",
                            "enhancers=[]", "output.report=false", "output.turntable=false", *args],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert not (tmp_path / "comparison.png").exists() and "no job of the sweep wrote a report.png" in again.stdout + again.stderr


@pytest.mark.slow
def test_a_sweep_stopped_by_a_failing_job_compares_the_jobs_before_it(tmp_path):
    args = [f"{k}={str(v).lower()}" for k, v in SMALL.items()]
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", "-m", f"hydra.sweep.dir={tmp_path}",
                          "enhancers=[appearance]", "enhancers.appearance.iterations=2",
                          "enhancers.appearance.lr=0.01,3e37", f"output.report_res={RES}", "output.turntable=false",
                          *args], capture_output=True, text=True, timeout=600)
    assert out.returncode != 0 and (tmp_path / "0" / "report.png").exists()
    assert Image.open(tmp_path / "comparison.png").size[0] == 2 * RES  # the input and job 0
