"""The run directory through the real CLI: Ctrl-C, the manifest, cleaning up after earlier runs,
``cli.log`` per run, and the demo's byte-identical result."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fancy123.io.atomic import atomic_write
from fancy123.io.rundir import MANIFEST, RunDir

from test_bad_input import grid_png, mesh_args, picture, run_cli, sphere_obj  # beside this file


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    return {"mesh": sphere_obj(d / "sphere.obj"), "views": grid_png(d / "grid.png"), "input": picture(d / "in.png")}


def test_ctrl_c_mid_stage_is_one_line_exit_130_and_no_output(tmp_path, inputs):
    run = tmp_path / "run"
    # numba compiles (and caches) the stage's kernels on first use; Ctrl-C during compilation
    # waits until it ends, so a short run first makes the interruption come at once.
    warm = run_cli(tmp_path / "warm", mesh_args(inputs, enhancers="[appearance]",
                                                **{"enhancers.appearance.iterations": "1"}))
    assert warm.returncode == 0, warm.stderr
    args = mesh_args(inputs, enhancers="[appearance]", **{"enhancers.appearance.iterations": "1000000"})
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    proc = subprocess.Popen([sys.executable, "-m", "fancy123.cli", f"hydra.run.dir={run}",
                             *[f"{k}={v}" for k, v in args.items()]],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    log = run / "cli.log"
    deadline = time.monotonic() + 240
    while "stage 1 appearance: started" not in (log.read_text() if log.exists() else ""):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the appearance stage never started"
        time.sleep(0.05)
    assert (run / "stages" / "00_backbone.glb").exists()  # the backbone's mesh was written ...
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines == ["fancy123: interrupted; the run's partial outputs were removed"], err
    # ... and removed with everything else the unfinished run wrote; no temporary file stays
    left = sorted(p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file())
    assert not [p for p in left if p.endswith((".glb", ".png", ".part"))], left
    assert json.loads((run / MANIFEST).read_text()) == {"outputs": []}


def _outputs(run: Path) -> set[str]:
    return {p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file() and ".hydra" not in p.parts}


def test_next_run_removes_stale_outputs_and_part_files_only(tmp_path, inputs):
    run = tmp_path / "run"
    first = run_cli(run, mesh_args(inputs, enhancers="[unproject,appearance]",
                                   **{"enhancers.appearance.iterations": "2", "output.report": "true",
                                      "output.turntable": "true", "output.turntable_frames": "2",
                                      "output.report_res": "32"}))
    assert first.returncode == 0, first.stderr
    listed = json.loads((run / MANIFEST).read_text())["outputs"]
    assert set(listed) == {"config.resolved.yaml", "stages/00_backbone.glb", "stages/01_unproject.glb",
                           "stages/02_appearance.glb", "stages/02_appearance_views.png", "mesh.glb", "report.png",
                           "turntable.gif"}
    # what an interrupted (killed) write leaves, and files the project did not write
    (run / ".mesh.k1l2m3.glb.part").write_bytes(b"")
    (run / "stages" / ".01_unproject.x9.glb.part").write_bytes(b"half a mesh")
    (run / "notes.txt").write_text("mine")
    (run / "result.json").write_text("{}")  # like fancy123-eval's per-object cache
    second = run_cli(run, mesh_args(inputs, enhancers="[unproject]"))
    assert second.returncode == 0, second.stderr
    assert _outputs(run) == {"config.resolved.yaml", "stages/00_backbone.glb", "stages/01_unproject.glb",
                             "mesh.glb", "notes.txt", "result.json", "cli.log", MANIFEST}
    assert (run / "notes.txt").read_text() == "mine"
    # cli.log holds this run only
    log = (run / "cli.log").read_text()
    assert log.count("stage 0 backbone: started") == 1 and "appearance" not in log


def test_refused_and_failed_runs_keep_the_previous_outputs_or_none(tmp_path, inputs):
    """A run refused before the backbone changes nothing; one that fails later leaves no outputs
    (the previous run's were removed when it started, its own when it failed)."""
    run = tmp_path / "run"
    assert run_cli(run, mesh_args(inputs)).returncode == 0
    before = {p: (run / p).read_bytes() for p in _outputs(run)}
    assert b"stage 0 backbone" in before["cli.log"]
    refused = run_cli(run, mesh_args(inputs, **{"enhancers.appearance.grid": "abc"}))
    assert refused.returncode == 2
    assert {p: (run / p).read_bytes() for p in before} == before  # cli.log too: opened at the first log line
    failed = run_cli(run, mesh_args(inputs, enhancers="[appearance]", **{"enhancers.appearance.lr": "3e37"}))
    assert failed.returncode == 2 and "the loss is inf" in failed.stderr
    assert _outputs(run) == {"cli.log", MANIFEST}


def test_run_dir_in_process(tmp_path):
    """The same rules for library callers: atomic writes are recorded and refused over inputs."""
    run_dir = tmp_path / "run"
    image = tmp_path / "in.png"
    image.write_bytes(b"x")
    rd = RunDir(run_dir, (str(image),))
    rd.check()
    rd.prepare()
    with rd.recording():
        with atomic_write(run_dir / "stages" / "00_x.glb") as tmp:
            tmp.write_bytes(b"mesh")
        with pytest.raises(Exception, match="refusing to overwrite an input"):
            with atomic_write(image) as tmp:
                tmp.write_bytes(b"y")
    with atomic_write(run_dir / "row.png") as tmp:  # outside recording (e.g. an evaluation cache)
        tmp.write_bytes(b"row")
    assert json.loads((run_dir / MANIFEST).read_text()) == {"outputs": ["stages/00_x.glb"]}
    assert image.read_bytes() == b"x"
    RunDir(run_dir).prepare()
    assert not (run_dir / "stages").exists() and (run_dir / "row.png").exists()


def test_run_dir_inside_a_backbone_folder_that_does_not_exist_yet(tmp_path):
    """A backbone's output folder (run mode writes it later) is an input folder already."""
    outputs = tmp_path / "tool_out"
    with pytest.raises(Exception, match="is an input folder"):
        RunDir(outputs / "0", (), folders=(str(outputs),)).check()
    assert not outputs.exists()
    RunDir(tmp_path / "run", (), folders=(str(outputs),)).check()


@pytest.mark.slow
def test_demo_mesh_is_byte_identical_across_runs(tmp_path):
    """`make demo` (the default pipeline on the bundled scan), twice."""
    meshes = []
    for name in ("a", "b"):
        out = run_cli(tmp_path / name, {"progress": "false"}, timeout=900)
        assert out.returncode == 0, out.stderr[-2000:]
        meshes.append((tmp_path / name / "mesh.glb").read_bytes())
    assert meshes[0] == meshes[1]


def test_run_dir_refused_from_the_command_line_gets_no_hydra_folder(tmp_path, inputs):
    """hydra.run.dir holding an input given beside it is refused before Hydra writes .hydra/ there."""
    run = tmp_path / "pictures"
    run.mkdir()
    pic = run / "in.png"
    pic.write_bytes(inputs["input"].read_bytes())
    out = run_cli(run, mesh_args(inputs, input=pic))
    assert out.returncode == 2 and "holds an input" in out.stderr, out.stderr
    assert sorted(p.name for p in run.iterdir()) == ["in.png"]
