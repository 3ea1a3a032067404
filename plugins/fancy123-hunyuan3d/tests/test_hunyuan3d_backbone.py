"""The hunyuan3d backbone on a sample folder laid out as Hunyuan3D-2's minimal_demo.py leaves it
(mesh.glb: the bare shape in its own scale; texture.glb: painted, in the paint renderer's
normalised frame), made by our renderer from the bundled scan, plus the views file its run mode
saves (the paint stage's side views); frame, enhancers, run-mode and views errors."""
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

pytest.importorskip("fancy123_hunyuan3d", reason="pip install -e plugins/fancy123-hunyuan3d")
from fancy123_hunyuan3d import Hunyuan3DConfig, provides  # noqa: E402
from fancy123_hunyuan3d.importer import hunyuan3d_backbone  # noqa: E402

# Hunyuan3D-2's frame as its code states it, written down here independently of the plugin's
# convention table: the paint renderer (hy3dgen/texgen/differentiable_renderer/mesh_render.py
# set_mesh) maps file (x, y, z) to its Z-up frame as (-x, z, -y); camera_utils.py get_mv_matrix
# puts the azimuth-0 camera (the view the input picture guides, weight 1 in texgen/pipelines.py)
# at the renderer's +y = the file's +Z, the azimuth-90 one at the renderer's -x = the file's +X,
# with the file's +Y up in the images. So front = +Z, top = +Y, the viewer's right = +X.
FRONT, TOP, RIGHT = np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])
# Paint normalisation (mesh_render.py set_mesh): bbox centre to the origin, 2 x radius = 1.15.
SCALE_FACTOR = 1.15
DIST, EXTENT, AZ = 1.45, 0.6, [0.0, 90.0, 180.0, 270.0]  # camera distance, ortho_scale / 2, side views
RES = 128
SHAPE_OFFSET, SHAPE_RADIUS = np.array([0.05, -0.03, 0.02]), 0.95  # mesh.glb: the shape's own scale


def to_file(v):
    v = np.asarray(v, dtype=np.float64)
    return v[:, :1] * RIGHT + v[:, 1:2] * TOP + v[:, 2:3] * FRONT


def normalised(v):
    c = (v.max(0) + v.min(0)) / 2
    return (v - c) * (SCALE_FACTOR / (2 * np.linalg.norm(v - c, axis=1).max()))


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(paths.EXAMPLE_OBJECT, radius=SCALE_FACTOR / 2)  # the paint frame's scale


def write_sample(folder, mesh, views=True, textured=True):
    """mesh.glb (shape), texture.glb (painted, normalised), input.png and the views file."""
    folder.mkdir(parents=True)
    v = to_file(mesh.vertices.numpy())
    shape = v / np.linalg.norm(v, axis=1).max() * SHAPE_RADIUS + SHAPE_OFFSET
    trimesh.Trimesh(shape, mesh.faces.numpy(), process=False).export(folder / "mesh.glb")
    if textured:
        tm = trimesh.Trimesh(normalised(v), mesh.faces.numpy(), process=False)
        if mesh.texture is not None:
            tex = Image.fromarray((mesh.texture.numpy() * 255 + 0.5).astype(np.uint8))
            tm.visual = trimesh.visual.TextureVisuals(uv=mesh.uv.numpy(),
                                                      material=trimesh.visual.material.SimpleMaterial(image=tex))
        else:
            tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=(mesh.vertex_colors.numpy() * 255).astype(np.uint8))
        tm.export(folder / "texture.glb")
    with torch.no_grad():
        front = render_rgba(mesh, Cameras.from_orbit([0], [0], DIST, 256, ortho_extent=EXTENT))[0]
        Image.fromarray((front.numpy() * 255 + 0.5).astype(np.uint8), mode="RGBA").save(folder / "input.png")
        if views:
            tiles = render_rgba(mesh, Cameras.from_orbit([0] * 4, AZ, DIST, RES, ortho_extent=EXTENT))  # RGBA
            write_views(folder, tiles, [0] * 4, AZ, DIST, ortho_extent=EXTENT, background=(1, 1, 1), source="test")


def compose_run(*overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        return compose("config", overrides=["backbone=hunyuan3d", "input_res=64", "output.report=false", *overrides])


def test_hunyuan3d_files_import_in_the_paint_frame_and_match_their_views(tmp_path, lion):
    write_sample(tmp_path / "lion", lion)
    state = hunyuan3d_backbone(Hunyuan3DConfig(outputs=str(tmp_path), sample="lion", input_res=64),
                               StageContext()).state
    assert state.mesh.texture is not None  # texture.glb comes first
    expect = torch.as_tensor(normalised(lion.vertices.numpy().astype(np.float64)), dtype=torch.float32)
    assert torch.allclose(state.mesh.vertices, expect, atol=1e-5)
    assert (state.mesh.face_normals() * lion.face_normals()).sum(-1).mean() > 0.99
    assert state.views.images.shape == (4, RES, RES, 4)
    with torch.no_grad():
        renders = render_rgba(state.mesh, state.views.cameras, background=(1, 1, 1))
    assert silhouette_iou(renders[..., 3], state.views.images[..., 3]) >= 0.98
    assert psnr(renders[..., :3], state.views.images[..., :3]) >= 30  # textured
    # the bare shape keeps its own scale in the file: normalised on import, backbone_frame undoes it
    shape = hunyuan3d_backbone(Hunyuan3DConfig(outputs=str(tmp_path), sample="lion", mesh_name="mesh.glb",
                                               input_res=32), StageContext()).state
    assert torch.allclose(shape.mesh.vertices, expect, atol=1e-4)
    file_v = trimesh.load(tmp_path / "lion" / "mesh.glb", force="mesh", process=False).vertices
    back = shape.mesh.vertices.double().numpy() @ shape.backbone_frame[:3, :3].T + shape.backbone_frame[:3, 3]
    assert np.allclose(back, file_v, atol=1e-4)


def test_hunyuan3d_frame_marker_lands_front_top_right(tmp_path):
    write_sample(tmp_path / "0", marker_mesh(subdivisions=3), views=False)
    mesh = hunyuan3d_backbone(Hunyuan3DConfig(outputs=str(tmp_path), input_res=32), StageContext()).state.mesh
    for name, axis in (("front", [0, 0, 1]), ("top", [0, 1, 0]), ("plus_x", [1, 0, 0])):
        c = marker_centroid(mesh.vertices, mesh.vertex_colors, name)
        assert np.dot(c / np.linalg.norm(c), axis) > 0.95, (name, c)


def test_hunyuan3d_runs_every_applicable_enhancer(tmp_path, lion):
    write_sample(tmp_path / "0", lion)
    # geometry fits MV normal maps, which this tool does not give (left out while its registration
    # does not declare needs={"normals"})
    names = [n for n in applicable_enhancers("hunyuan3d", Hunyuan3DConfig(outputs=str(tmp_path))) if n != "geometry"]
    assert {"unproject", "appearance", "camera_search", "fidelity", "input_mse"} <= set(names), names
    short = {**fast_settings(names), **{}}
    result = run_pipeline(compose_run(f"backbone.outputs={tmp_path}", f"enhancers=[{','.join(names)}]",
                                      *(f"{k}={v}" for k, v in short.items())))
    assert [r.name for r in result.history] == ["backbone", *names]
    assert result.state.mesh.vertex_colors is not None and torch.isfinite(result.state.mesh.vertices).all()


def test_hunyuan3d_without_views_file(tmp_path, lion):
    write_sample(tmp_path / "0", lion, views=False, textured=False)
    with pytest.raises(InputError, match=r"fancy123_views\.png: not found; Hunyuan3D-2 saves no multiview images") as err:
        hunyuan3d_backbone(Hunyuan3DConfig(outputs=str(tmp_path), views=True, input_res=32), StageContext())
    assert "\n" not in str(err.value)
    state = hunyuan3d_backbone(Hunyuan3DConfig(outputs=str(tmp_path), input_res=32), StageContext()).state
    assert state.views is None and state.mesh.texture is None  # the bare shape, grey
    assert provides(Hunyuan3DConfig(outputs=str(tmp_path))) == set()
    assert provides(Hunyuan3DConfig(run=True, texture=False)) == set() and provides(Hunyuan3DConfig(run=True)) == {"views"}
    with pytest.raises(InputError, match=r"enhancer 'appearance' needs multiview "
                                         r".*it provides MV images when .*fancy123_views\.png"):
        run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[appearance]"))


def test_hunyuan3d_run_mode_says_what_is_missing(tmp_path, monkeypatch, lion):
    write_sample(tmp_path / "in", lion, views=False)
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    monkeypatch.setenv("HY3DGEN_MODELS", str(tmp_path / "empty_hy3dgen"))
    run = dict(run=True, outputs=str(tmp_path / "out"), input=str(tmp_path / "in" / "input.png"))
    with pytest.raises(InputError, match=r"^Hunyuan3D-2 weights not found: put hunyuan3d-dit-v2-0/config\.yaml, "
                                         r"hunyuan3d-dit-v2-0/model\.fp16\.safetensors, hunyuan3d-paint-v2-0, hunyuan3d-delight-v2-0 from "
                                         r"https://huggingface\.co/tencent/Hunyuan3D-2 .*backbone\.weights=DIR") as err:
        hunyuan3d_backbone(Hunyuan3DConfig(**run), StageContext())
    assert "\n" not in str(err.value)
    models = tmp_path / "empty_hy3dgen" / "tencent" / "Hunyuan3D-2" / "hunyuan3d-dit-v2-0"
    models.mkdir(parents=True)
    (models / "config.yaml").write_text("")
    (models / "model.fp16.safetensors").write_bytes(b"")
    (tmp_path / "no_code").mkdir()
    # a shape-only run needs only the shape model, found in hy3dgen's own cache; then the code is missing
    with pytest.raises(InputError, match=r"^Hunyuan3D-2 run mode needs the upstream code: Hunyuan3D-2's code \(git "
                                         r"clone https://github\.com/Tencent/Hunyuan3D-2") as err:
        hunyuan3d_backbone(Hunyuan3DConfig(**run, texture=False, package_path=str(tmp_path / "no_code")), StageContext())
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="weights not found"):  # painting also needs the paint models
        hunyuan3d_backbone(Hunyuan3DConfig(**run, package_path=str(tmp_path / "no_code")), StageContext())
    assert not any((tmp_path / "out").rglob("*.glb"))
