"""Evaluating a backbone's real outputs (import mode): the input pictures ``fancy123-eval inputs``
writes, a one-object data folder (the bundled lion) whose "backbone outputs" are written by our
renderer in InstantMesh's stock run.py layout (``images/<name>.png``, ``meshes/<name>.obj`` in its
mirrored file frame), imported by a test-only plugin backbone with the settings every backbone
plugin has (``outputs``, ``sample``), then aligned to the scan and scored. In process, at small
sizes."""
import csv
import dataclasses
import importlib.util
import json
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from fancy123 import hookimpl
from fancy123.api import compose
from fancy123.backbones.config import MeshBackboneConfig
from fancy123.backbones.mesh import mesh_backbone
from fancy123.config import ConfigError, param
from fancy123.conventions import get_convention
from fancy123.enhancers.camera_search import CameraSearchConfig
from fancy123.eval import runner
from fancy123.eval.imported import InputSet, align_ground_truth, render_input, sample_files, write_inputs
from fancy123.io import load_gso_object
from fancy123.io.atomic import atomic_write
from fancy123.io.images import load_input_image, merge_grid, save_image
from fancy123.paths import EXAMPLE_OBJECT, REPO_ROOT
from fancy123.registry import get_plugin_manager
from fancy123.render import render_rgba
from fancy123.state import InputError, Mesh, State
from fancy123.testing import marker_mesh, registered_conventions

SMALL = {"eval.res": 64, "eval.samples": 2000, "eval.metrics": ["psnr", "ssim", "cd", "fscore", "normal_err"],
         "input_res": 128, "progress": False}
PICTURE_RES = 256
# where a perfect input-aligned backbone puts the scan: the input camera (azimuth -30) at azimuth 0,
# at its own scale and centre
BACKBONE_SCALE, BACKBONE_SHIFT = 0.9, (0.04, -0.02, 0.03)


def rotation_about_y(degrees: float) -> torch.Tensor:
    """(3, 3) rotation about +Y; a camera's azimuth (atan2(x, z)) grows with it."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=torch.float32)


def _example_script():
    spec = importlib.util.spec_from_file_location("make_instantmesh_example",
                                                  REPO_ROOT / "examples" / "make_instantmesh_example.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@dataclass
class LayoutConfig:
    """A test-only import-mode backbone over InstantMesh's stock layout."""

    outputs: str | None = param(None, "the folder the tool wrote")
    sample: str = param("", "the sample's name inside outputs")
    run: bool = param(False, "run mode (not in this test backbone)")
    convention: str = param("instantmesh", "the files' convention (InstantMesh's file frame and views)")
    input: str | None = param(None, "the input picture", follows="${input}")
    input_res: int = param(512, "side of the recentred input image", ge=16, follows="${input_res}")


def layout_backbone(cfg: LayoutConfig, ctx):
    out = Path(cfg.outputs)
    mesh, views = out / "meshes" / f"{cfg.sample}.obj", out / "images" / f"{cfg.sample}.png"
    if not mesh.is_file():
        raise InputError(f"backbone.outputs={out}: no meshes/{cfg.sample}.obj")
    return mesh_backbone(MeshBackboneConfig(mesh=str(mesh), views=str(views), input=cfg.input,
                                            input_res=cfg.input_res, convention=cfg.convention), ctx)


class _LayoutPlugin:
    @hookimpl
    def fancy123_register_backbones(self, register):
        register("stock_layout_test", layout_backbone, "InstantMesh stock layout (test)", config=LayoutConfig,
                 provides={"views"})


@pytest.fixture
def layout_backbone_plugin():
    pm = get_plugin_manager()
    pm.register(_LayoutPlugin(), name="b3-stock-layout-test")
    yield "stock_layout_test"
    pm.unregister(name="b3-stock-layout-test")


def backbone_frame_scan(scan: Mesh, yaw: float = 30.0) -> Mesh:
    """The scan as a perfect input-aligned backbone returns it: turned by ``yaw`` about Y (30: the
    input camera at azimuth -30 moves to 0), scaled and shifted."""
    v = scan.vertices @ rotation_about_y(yaw).T * BACKBONE_SCALE + torch.tensor(BACKBONE_SHIFT)
    return scan.with_(vertices=v)


def write_stock_layout(mesh: Mesh, outputs: Path, name: str) -> None:
    """``mesh`` (textured, in InstantMesh's project frame) written as InstantMesh's run.py does:
    the MV grid (6 tiles of 320^2, 3 x 2, white) and the vertex-coloured OBJ in its mirrored file
    frame with reversed winding (as examples/make_instantmesh_example.py)."""
    conv = get_convention("instantmesh")
    with torch.no_grad():
        views = render_rgba(mesh, conv.mv_cameras(), background=conv.background)
    save_image(merge_grid(views[..., :3], *conv.grid), outputs / "images" / f"{name}.png")
    colors = _example_script().vertex_colors_from_texture(mesh)
    file_v = mesh.vertices.double() @ torch.linalg.inv(torch.tensor(conv.mesh_matrix())).T
    tm = trimesh.Trimesh(file_v.numpy(), mesh.faces.flip(-1).numpy(), process=False,
                         vertex_colors=(colors.clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8))
    path = outputs / "meshes" / f"{name}.obj"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text(trimesh.exchange.obj.export_obj(tm, include_color=True, include_texture=False))


@pytest.fixture
def folder(tmp_path):
    """data/lion (the scan), inputs/ (its picture at elevation 0, azimuth -30), outputs/ (stock layout)."""
    root = tmp_path / "data"
    shutil.copytree(EXAMPLE_OBJECT, root / "lion")
    inputs = write_inputs(root, ["lion"], tmp_path / "inputs", res=PICTURE_RES)
    write_stock_layout(backbone_frame_scan(load_gso_object(root / "lion")), tmp_path / "outputs", "lion")
    return tmp_path, inputs


def _cfg(tmp_path, backbone, enhancers=(), outputs="outputs", **settings):
    return compose(backbone, list(enhancers), config_name="eval_config",
                   **{**SMALL, "data.root": str(tmp_path / "data"), "data.inputs": str(tmp_path / "inputs"),
                      "backbone.outputs": str(tmp_path / outputs), **settings})


def _rows(run):
    return {r["stage"]: r for r in csv.DictReader(open(run / "per_object.csv"))}


def test_inputs_record_the_protocol_camera(folder):
    tmp_path, inputs = folder
    record = json.loads((tmp_path / "inputs" / "inputs.json").read_text())
    # InstantMesh's input optics (distance 4, FOV 30) hold the whole normalised scan
    assert {k: record[k] for k in ("elevation", "azimuth", "distance", "fov_y_deg", "res", "convention")} == {
        "elevation": 0.0, "azimuth": -30.0, "distance": 4.0, "fov_y_deg": 30.0, "res": 256, "convention": "instantmesh"}
    assert InputSet.read(tmp_path / "inputs") == inputs
    picture = load_input_image(inputs.picture("lion"), res=PICTURE_RES, recentre=False)
    # straight alpha: on white it is the scan's render on white at that camera
    scan = load_gso_object(tmp_path / "data" / "lion")
    cam = get_convention("instantmesh").input_cameras(0.0, -30.0, res=PICTURE_RES)
    with torch.no_grad():
        on_white = render_rgba(scan, cam, background=(1, 1, 1))[0]
    a = picture[..., 3:]
    assert (picture[..., :3] * a + 1 - a - on_white[..., :3]).abs().max() < 0.02
    assert (a[..., 0] - on_white[..., 3]).abs().max() < 0.01


def test_real_outputs_are_aligned_and_every_stage_scored(folder, layout_backbone_plugin, monkeypatch):
    tmp_path, _ = folder
    seen = []
    real = runner.run_pipeline

    def spy(*args, **kwargs):  # what the pipeline (and so every enhancer) was handed
        result = real(*args, **kwargs)
        seen.append(result)
        return result

    monkeypatch.setattr(runner, "run_pipeline", spy)
    run = tmp_path / "run"
    summary = runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, ["unproject"]), run)
    assert summary["objects"] == 1 and "skipped" not in summary
    rows = _rows(run)
    assert list(rows) == ["backbone", "unproject"]
    b = {k: float(v) for k, v in rows["backbone"].items() if k not in ("object", "stage") and v != ""}
    # a perfect backbone output, once aligned: the scan's own scores up to colour sampling
    assert b["psnr"] > 27 and b["cd"] < 0.005 and b["fscore"] > 0.999 and b["normal_err"] < 3
    assert b["align_scale"] == pytest.approx(BACKBONE_SCALE, rel=1e-3)
    # the picture as written, at its true camera moved into the backbone's frame
    assert b["input_iou"] > 0.97 and b["input_psnr"] > 24
    # InstantMesh: the true elevation, 0 (seen from the origin: the output is off centre)
    assert b["input_elevation_true"] == pytest.approx(0.0, abs=1.5)
    assert float(rows["unproject"]["psnr"]) > 27 and "mv_disagreement" in rows["unproject"]
    # the scan went to evaluation only: the pipeline's result holds no ground truth
    assert len(seen) == 1 and seen[0].ground_truth is None and seen[0].eval_info == {}

    # the same files posed like the scan (not like the input view): alignment cannot hide it
    write_stock_layout(backbone_frame_scan(load_gso_object(tmp_path / "data" / "lion"), yaw=0.0),
                       tmp_path / "wrong", "lion")
    runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, outputs="wrong"), tmp_path / "run_wrong")
    wrong = {k: float(v) for k, v in _rows(tmp_path / "run_wrong")["backbone"].items() if k not in ("object", "stage") and v != ""}
    assert wrong["psnr"] < b["psnr"] - 3 and wrong["normal_err"] > b["normal_err"] + 10


SEARCH = {"eval.align_search.metric": "mse", "eval.align_search.res": 48}


def test_camera_search_alignment_in_an_evaluation(folder, layout_backbone_plugin):
    """eval.align=camera_search on InstantMesh's files (input-aligned: the search finds the
    elevation), and eval.align=auto on a backbone not posed like the input (a test convention
    with input_aligned=False: the full search), whose output is turned by an unknown yaw."""
    tmp_path, _ = folder
    runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, **SEARCH, **{"eval.align": "camera_search"}),
                    tmp_path / "run")
    b = summary_row(tmp_path / "run")
    assert b["align_elevation_found"] == pytest.approx(0.0, abs=1.5) and b["psnr"] > 27 and b["input_iou"] > 0.95

    unposed = dataclasses.replace(get_convention("instantmesh"), name="unposed_test", input_aligned=False,
                                  azimuth_absolute=True)
    write_stock_layout(backbone_frame_scan(load_gso_object(tmp_path / "data" / "lion"), yaw=105.0),
                       tmp_path / "unposed", "lion")  # the input camera (azimuth -30) lands at azimuth 75
    with registered_conventions(unposed):
        runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, outputs="unposed", **SEARCH,
                             **{"backbone.convention": "unposed_test", "eval.align_search.elevation_step": 15,
                                "eval.align_search.azimuth_step": 15}), tmp_path / "run_unposed")
    u = summary_row(tmp_path / "run_unposed")
    assert u["align_azimuth_found"] == pytest.approx(75.0, abs=1.5)
    assert u["align_elevation_found"] == pytest.approx(0.0, abs=1.5)
    assert u["psnr"] > 27 and u["cd"] < 0.005 and u["input_iou"] > 0.95


def summary_row(run, stage="backbone"):
    return {k: float(v) for k, v in _rows(run)[stage].items() if k not in ("object", "stage") and v != ""}


def test_objects_without_outputs_are_skipped_in_one_line(folder, layout_backbone_plugin, caplog):
    tmp_path, _ = folder
    shutil.copytree(EXAMPLE_OBJECT, tmp_path / "data" / "cat")  # an object with no sample in outputs/
    write_inputs(tmp_path / "data", ["cat", "lion"], tmp_path / "inputs", res=PICTURE_RES)
    run = tmp_path / "run"
    with caplog.at_level("WARNING", logger="fancy123.eval.runner"):
        summary = runner.evaluate(_cfg(tmp_path, layout_backbone_plugin), run)
    assert summary["objects"] == 1 and list(summary["skipped"]) == ["cat"]
    assert "no meshes/cat.obj" in summary["skipped"]["cat"]
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("cat: skipped")]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert {r["object"] for r in csv.DictReader(open(run / "per_object.csv"))} == {"lion"}
    assert "Skipped (no usable backbone outputs): cat" in (run / "summary.md").read_text()
    assert json.loads((run / "summary.json").read_text())["skipped"] == summary["skipped"]

    # no object with outputs at all: one clear error
    with pytest.raises(InputError, match="no usable sample for any of the 2 objects"):
        runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, outputs="data"), tmp_path / "run_none")


def test_a_changed_sample_file_recomputes_its_object(folder, layout_backbone_plugin, monkeypatch):
    tmp_path, _ = folder
    calls = []
    real = runner.evaluate_object
    monkeypatch.setattr(runner, "evaluate_object", lambda cfg, name, *a, **k: calls.append(name) or real(cfg, name, *a, **k))
    cfg = _cfg(tmp_path, layout_backbone_plugin, **{"eval.metrics": ["psnr"]})
    run = tmp_path / "run"
    runner.evaluate(cfg, run)
    runner.evaluate(cfg, run)
    assert calls == ["lion"]  # unchanged: reused
    assert [p.relative_to(tmp_path / "outputs").as_posix() for p in sample_files(tmp_path / "outputs", "lion")] == [
        "images/lion.png", "meshes/lion.obj"]
    obj = tmp_path / "outputs" / "meshes" / "lion.obj"
    obj.write_text(obj.read_text() + "\n# regenerated\n")
    runner.evaluate(cfg, run)
    assert calls == ["lion", "lion"]
    picture = tmp_path / "inputs" / "lion.png"
    picture.write_bytes(picture.read_bytes() + b"\0")  # a PNG with trailing bytes still decodes
    runner.evaluate(cfg, run)
    assert calls == ["lion", "lion", "lion"]


def test_settings_an_import_evaluation_needs(folder, layout_backbone_plugin):
    tmp_path, _ = folder
    with pytest.raises(ConfigError, match="backbone.outputs: set it"):
        runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, **{"backbone.outputs": None}), tmp_path / "r")
    with pytest.raises(ConfigError, match="data.inputs: set it"):
        runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, **{"data.inputs": None}), tmp_path / "r")
    with pytest.raises(InputError, match="no inputs.json"):
        runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, **{"data.inputs": str(tmp_path / "data")}),
                        tmp_path / "r")
    with pytest.raises(ConfigError, match="eval.align"):
        runner.evaluate(_cfg(tmp_path, layout_backbone_plugin, **{"eval.align": "bbox"}), tmp_path / "r")


def test_camera_search_aligns_a_backbone_not_posed_like_the_input():
    """A backbone whose output is turned by an unknown yaw (not input-aligned, as TRELLIS), at its
    own scale and centre: the search finds the picture's camera on its mesh and the scan lands
    on the mesh."""
    conv = dataclasses.replace(get_convention("instantmesh"), name="unposed_test", input_aligned=False,
                               azimuth_absolute=True)
    scan = marker_mesh(subdivisions=3)
    yaw = 100.0  # the true camera (azimuth -30 of the scan) sits at azimuth 70 of the output
    out = scan.with_(vertices=scan.vertices @ rotation_about_y(yaw).T * 0.7 + torch.tensor([0.05, 0.0, -0.05]))
    inputs = InputSet.for_convention(".", "instantmesh", 0.0, -30.0, 96)
    picture = render_input(scan, inputs)
    state = State(input_image=picture, mesh=out, convention=conv.name)
    search = CameraSearchConfig(metric="mse", res=48, elevation_step=10, azimuth_step=10)
    with registered_conventions(conv):
        aligned, cam, info = align_ground_truth(scan, state, inputs, "auto", search)
    assert info["align_azimuth_found"] == pytest.approx(-30.0 + yaw, abs=1.5)
    assert info["align_elevation_found"] == pytest.approx(0.0, abs=1.5)
    assert info["align_scale"] == pytest.approx(0.7, rel=0.02)
    err = (aligned.vertices - out.vertices).norm(dim=-1)
    assert float(err.max()) < 0.03 * 0.7 * 2  # within 3% of the extent
    # the picture's camera in the output's frame sees the output as the picture shows the scan
    with torch.no_grad():
        seen = render_rgba(out, cam, background=(0, 0, 0))[0]
    inter = ((seen[..., 3] > 0.5) & (picture[..., 3] > 0.5)).sum()
    union = ((seen[..., 3] > 0.5) | (picture[..., 3] > 0.5)).sum()
    assert float(inter / union) > 0.95


def test_input_picture_is_rendered_at_the_given_camera():
    scan = marker_mesh(subdivisions=2)
    rgba = render_input(scan, InputSet.for_convention(".", "instantmesh", 0.0, 0.0, 64))
    assert rgba.shape == (64, 64, 4)
    covered = rgba[..., 3] > 0.99
    # from the front (+Z), the red front marker faces the camera
    red = (rgba[..., 0] > 0.8) & (rgba[..., 1] < 0.2) & (rgba[..., 2] < 0.2) & covered
    assert int(red.sum()) > 20


def test_inputs_hold_the_whole_scan_in_narrow_optics():
    """A convention whose input camera is close (LGM-like: distance 1.5, FOV-y 49.1) is moved back
    so the normalised scan (bounding radius 1) is not cut off; the picture's border stays empty."""
    close = dataclasses.replace(get_convention("instantmesh"), name="close_test", input_distance=1.5,
                                input_fov_y_deg=49.1)
    with registered_conventions(close):
        inputs = InputSet.for_convention(".", "close_test", 0.0, -30.0, 64)
    assert inputs.distance == pytest.approx(1.02 / math.sin(math.radians(49.1 / 2)))
    scan = load_gso_object(EXAMPLE_OBJECT)
    alpha = render_input(scan, inputs)[..., 3]
    border = torch.cat([alpha[0], alpha[-1], alpha[:, 0], alpha[:, -1]])
    assert float(border.max()) == 0.0 and float(alpha.max()) == 1.0


@pytest.mark.slow
def test_inputs_command_writes_the_pictures(tmp_path):
    root = tmp_path / "data"
    shutil.copytree(EXAMPLE_OBJECT, root / "lion")
    out = subprocess.run([sys.executable, "-m", "fancy123.eval.cli", "inputs", "--data", str(root), "--out",
                          str(tmp_path / "inputs"), "--res", "64"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "wrote 1 input pictures (instantmesh optics, elevation 0, azimuth -30, distance 4, 64 px)" in out.stdout
    assert (tmp_path / "inputs" / "lion.png").is_file() and (tmp_path / "inputs" / "inputs.json").is_file()
    bad = subprocess.run([sys.executable, "-m", "fancy123.eval.cli", "inputs", "--data", str(tmp_path / "nothing"),
                          "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "not a folder" in bad.stderr


def _instantmesh_plugin():
    from fancy123.registry import build_registry
    if "instantmesh" not in build_registry().names("backbone"):
        pytest.skip("needs the instantmesh backbone plugin: pip install -e plugins/fancy123-instantmesh")
    return "instantmesh"


def test_the_instantmesh_plugin_imports_its_stock_layout_for_evaluation(folder):
    tmp_path, _ = folder
    run = tmp_path / "run"
    summary = runner.evaluate(_cfg(tmp_path, _instantmesh_plugin(), ["unproject"]), run)
    assert summary["objects"] == 1
    b = summary["stages"]["backbone"]
    assert b["psnr"] > 27 and b["cd"] < 0.005 and b["normal_err"] < 3 and b["input_iou"] > 0.97
    assert b["align_scale"] == pytest.approx(BACKBONE_SCALE, rel=1e-3)
    assert summary["stages"]["unproject"]["psnr"] > 27


@pytest.mark.slow
def test_eval_cli_on_instantmesh_outputs(folder):
    """The documented commands end to end: fancy123-eval inputs (done by the fixture, in process),
    then fancy123-eval backbone=instantmesh over the outputs, one object with and one without."""
    tmp_path, _ = folder
    backbone = _instantmesh_plugin()
    shutil.copytree(EXAMPLE_OBJECT, tmp_path / "data" / "cat")
    write_inputs(tmp_path / "data", ["cat", "lion"], tmp_path / "inputs", res=PICTURE_RES)
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "fancy123.eval.cli", f"backbone={backbone}",
                          f"backbone.outputs={tmp_path / 'outputs'}", f"data.root={tmp_path / 'data'}",
                          f"data.inputs={tmp_path / 'inputs'}", "enhancers=[unproject]", f"hydra.run.dir={run}",
                          *[f"{k}={v}" for k, v in SMALL.items() if k != "eval.metrics"],
                          "eval.metrics=[psnr,cd,normal_err]"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "evaluated 1 objects" in out.stdout and "skipped 1 without usable backbone outputs: cat" in out.stdout
    summary = json.loads((run / "summary.json").read_text())
    assert list(summary["skipped"]) == ["cat"] and summary["stages"]["backbone"]["psnr"] > 27
