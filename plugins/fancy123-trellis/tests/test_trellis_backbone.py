"""The trellis backbone on a GLB laid out exactly as TRELLIS's to_glb writes it (UV texture, PBR
base colour, the model's Z-up frame rotated to Y up), the object turned away from the input
view as TRELLIS's output is, made by our renderer from the bundled scan, plus the views file its
run mode saves; frame, full camera search, enhancers, run-mode and views errors."""
import math

import numpy as np
import pytest
import torch
import trimesh
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from PIL import Image

from fancy123 import paths
from fancy123.backbones.views_file import write_views
from fancy123.cameras import Cameras
from fancy123.components import StageContext
from fancy123.io import load_gso_object
from fancy123.metrics.image import psnr, silhouette_iou
from fancy123.pipeline import run_pipeline
from fancy123.render import render_rgba
from fancy123.state import InputError
from fancy123.testing import applicable_enhancers, fast_settings, marker_centroid, marker_mesh

pytest.importorskip("fancy123_trellis", reason="pip install -e plugins/fancy123-trellis")
from fancy123_trellis import TrellisConfig, provides  # noqa: E402
from fancy123_trellis.importer import trellis_backbone  # noqa: E402

# TRELLIS's frames as its code states them, written down here independently of the plugin's
# convention table. Model frame: Z up (render_utils.py @06feb3a yaw_pitch_r_fov_to_extrinsics_
# intrinsics: up [0, 0, 1], camera at r (sin yaw cos pitch, cos yaw cos pitch, sin pitch)). The
# yaw-180 camera sits on -y: the side glTF calls the front once exported; right = lookat x up
# = +x there. GLB export (trellis/utils/postprocessing_utils.py to_glb): "Rotate from z-up to
# y-up", vertices @ [[1, 0, 0], [0, 0, -1], [0, 1, 0]].
FRONT, TOP, RIGHT = np.array([0, -1.0, 0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0])
TO_GLB = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)
DIST, FOV, AZ = 2.0, 40.0, [0.0, 90.0, 180.0, 270.0]  # render_video defaults; the run mode's views
TURN = 90.0  # TRELLIS's output is not posed like the input: here the object is turned 90 deg about up
RES = 128


def turned(mesh, degrees):
    """``mesh`` turned about +Y by ``degrees`` (the input view's front then faces azimuth ``degrees``)."""
    a = math.radians(degrees)
    rot = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    return mesh.with_(vertices=mesh.vertices @ rot.T)


def glb_of(mesh, path):
    """Write ``mesh`` (project frame) as TRELLIS's to_glb would: to the model frame, then TO_GLB."""
    v = mesh.vertices.numpy().astype(np.float64)
    model = v[:, :1] * RIGHT + v[:, 1:2] * TOP + v[:, 2:3] * FRONT
    tm = trimesh.Trimesh(model @ TO_GLB, mesh.faces.numpy(), process=False)
    if mesh.texture is not None:
        tex = Image.fromarray((mesh.texture.numpy() * 255 + 0.5).astype(np.uint8))
        material = trimesh.visual.material.PBRMaterial(roughnessFactor=1.0, baseColorTexture=tex,
                                                       baseColorFactor=np.array([255, 255, 255, 255], np.uint8))
        tm.visual = trimesh.visual.TextureVisuals(uv=mesh.uv.numpy(), material=material)
    else:
        tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=(mesh.vertex_colors.numpy() * 255).astype(np.uint8))
    tm.export(path)


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(paths.EXAMPLE_OBJECT, radius=0.5)  # inside TRELLIS's [-0.5, 0.5]^3


def write_sample(folder, mesh, views=True, turn=TURN):
    """<folder>/sample.glb (the object turned by ``turn``), input.png (the unturned front view,
    FOV 40) and the views file, as the run mode leaves them."""
    folder.mkdir(parents=True)
    out = turned(mesh, turn)
    glb_of(out, folder / "sample.glb")
    with torch.no_grad():
        front = render_rgba(mesh, Cameras.from_orbit([0], [0], DIST, 256, fov_y_deg=FOV))[0]
        Image.fromarray((front.numpy() * 255 + 0.5).astype(np.uint8), mode="RGBA").save(folder / "input.png")
        if views:
            tiles = render_rgba(out, Cameras.from_orbit([0] * 4, AZ, DIST, RES, fov_y_deg=FOV))[..., :3]
            write_views(folder, tiles, [0] * 4, AZ, DIST, fov_y_deg=FOV, background=(1, 1, 1), source="test")
    return out


def compose_run(*overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        return compose("config", overrides=["backbone=trellis", "input_res=64", "output.report=false", *overrides])


def test_trellis_glb_imports_as_written_and_matches_its_views(tmp_path, lion):
    out = write_sample(tmp_path / "lion", lion)
    state = trellis_backbone(TrellisConfig(outputs=str(tmp_path), sample="lion", input_res=64), StageContext()).state
    assert state.mesh.texture is not None
    assert torch.allclose(state.mesh.vertices, out.vertices, atol=1e-5)
    assert (state.mesh.face_normals() * out.face_normals()).sum(-1).mean() > 0.99
    assert state.views.images.shape == (4, RES, RES, 4)
    with torch.no_grad():
        renders = render_rgba(state.mesh, state.views.cameras, background=(1, 1, 1))
    assert silhouette_iou(renders[..., 3], state.views.images[..., 3]) >= 0.98
    assert psnr(renders[..., :3], state.views.images[..., :3]) >= 30  # textured
    # the flat layout <outputs>/<sample>.glb imports the same mesh
    (tmp_path / "lion" / "sample.glb").rename(tmp_path / "flat.glb")
    flat = trellis_backbone(TrellisConfig(outputs=str(tmp_path), sample="flat", input=str(tmp_path / "lion" / "input.png"),
                                          input_res=32), StageContext()).state
    assert torch.allclose(flat.mesh.vertices, out.vertices, atol=1e-5) and flat.views is None


def test_trellis_frame_marker_lands_front_top_right(tmp_path):
    write_sample(tmp_path / "0", marker_mesh(subdivisions=3), views=False, turn=0.0)
    mesh = trellis_backbone(TrellisConfig(outputs=str(tmp_path), input_res=32), StageContext()).state.mesh
    for name, axis in (("front", [0, 0, 1]), ("top", [0, 1, 0]), ("plus_x", [1, 0, 0])):
        c = marker_centroid(mesh.vertices, mesh.vertex_colors, name)
        assert np.dot(c / np.linalg.norm(c), axis) > 0.95, (name, c)


def test_trellis_full_camera_search_and_every_applicable_enhancer(tmp_path, lion):
    write_sample(tmp_path / "0", lion)
    # geometry fits MV normal maps, which this tool does not give (left out while its registration
    # does not declare needs={"normals"})
    names = [n for n in applicable_enhancers("trellis", TrellisConfig(outputs=str(tmp_path))) if n != "geometry"]
    assert {"unproject", "appearance", "camera_search", "fidelity", "input_mse"} <= set(names), names
    short = {**fast_settings(names), **{"enhancers.camera_search.fov_range": "[30,40]", "enhancers.camera_search.azimuth_step": 45.0}}
    result = run_pipeline(compose_run(f"backbone.outputs={tmp_path}", f"enhancers=[{','.join(names)}]",
                                      *(f"{k}={v}" for k, v in short.items())))
    assert [r.name for r in result.history] == ["backbone", *names]
    # mode auto is full for TRELLIS (input_aligned=False): the azimuth was searched and found
    found = result.history[1 + names.index("camera_search")].info["input_azimuth_found"]
    assert abs((found - TURN + 180) % 360 - 180) <= 25, found
    assert torch.isfinite(result.state.mesh.vertices).all()


def test_trellis_without_views_file(tmp_path, lion):
    write_sample(tmp_path / "0", lion, views=False)
    with pytest.raises(InputError, match=r"fancy123_views\.png: not found; TRELLIS saves no multiview images") as err:
        trellis_backbone(TrellisConfig(outputs=str(tmp_path), views=True, input_res=32), StageContext())
    assert "\n" not in str(err.value)
    assert trellis_backbone(TrellisConfig(outputs=str(tmp_path), input_res=32), StageContext()).state.views is None
    assert provides(TrellisConfig(outputs=str(tmp_path))) == set()
    with pytest.raises(InputError, match=r"enhancer 'appearance' needs multiview "
                                         r".*it provides MV images when .*fancy123_views\.png"):
        run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[appearance]"))


def test_trellis_run_mode_says_what_is_missing(tmp_path, monkeypatch, lion):
    write_sample(tmp_path / "in", lion, views=False)
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    run = dict(run=True, outputs=str(tmp_path / "out"), input=str(tmp_path / "in" / "input.png"))
    with pytest.raises(InputError, match=r"^TRELLIS weights not found: put pipeline\.json from "
                                         r"https://huggingface\.co/microsoft/TRELLIS-image-large .*backbone\.weights=DIR") as err:
        trellis_backbone(TrellisConfig(**run), StageContext())
    assert "\n" not in str(err.value)
    weights = tmp_path / "w"
    weights.mkdir()
    (weights / "pipeline.json").write_text("{}")
    (tmp_path / "no_code").mkdir()
    with pytest.raises(InputError, match=r"^TRELLIS run mode needs the upstream code: TRELLIS's code \(git clone "
                                         r"--recurse-submodules https://github\.com/microsoft/TRELLIS") as err:
        trellis_backbone(TrellisConfig(**run, weights=str(weights), package_path=str(tmp_path / "no_code")),
                         StageContext())
    assert "\n" not in str(err.value)
    assert not any((tmp_path / "out").rglob("sample.glb"))
