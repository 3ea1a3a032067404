"""The triposr backbone on files laid out exactly as TripoSR writes them, made by our renderer
from the bundled scan (mesh.obj with vertex colours in TripoSR's Z-up frame, input.png on 50%
grey), plus the views file its run mode saves; frame, enhancers, run-mode and views errors."""
import numpy as np
import pytest
import torch
import trimesh
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from PIL import Image

from fancy123 import paths
from fancy123.backbones.defects import sample_texture
from fancy123.backbones.views_file import write_views
from fancy123.cameras import Cameras
from fancy123.components import StageContext
from fancy123.io import load_gso_object
from fancy123.metrics.image import psnr, silhouette_iou
from fancy123.pipeline import run_pipeline
from fancy123.render import render_rgba
from fancy123.state import InputError
from fancy123.testing import applicable_enhancers, fast_settings, marker_centroid, marker_mesh

pytest.importorskip("fancy123_triposr", reason="pip install -e plugins/fancy123-triposr")
from fancy123_triposr import TripoSRConfig, provides  # noqa: E402
from fancy123_triposr.importer import triposr_backbone  # noqa: E402

# TripoSR's frame as its code states it, written down here independently of the plugin's
# convention table: tsr/utils.py (VAST-AI-Research/TripoSR @68ce8c2, get_spherical_cameras):
# "right hand coordinate system, x back, y right, z up"; the azimuth-0 camera (the input view)
# sits at (d, 0, 0) with up +z and right = lookat x up = +y. So the object's front (toward the
# input camera) is +x, its top +z, and the viewer's right (project +X) is +y.
FRONT, TOP, RIGHT = np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
# tsr/system.py @3f54efe render(): elevation 0, distance 1.9, FOV-y 40; run.py @89067b1 --render
# azimuths torch.linspace(0, 360, n + 1)[:n] (n = 4 here), NeRF composited on white.
DIST, FOV, AZ = 1.9, 40.0, [0.0, 90.0, 180.0, 270.0]
RES = 128


def to_triposr(v):
    """Project-frame points (X right, Y up, Z toward the input camera) -> TripoSR's file frame."""
    v = np.asarray(v, dtype=np.float64)
    return v[:, :1] * RIGHT + v[:, 1:2] * TOP + v[:, 2:3] * FRONT


@pytest.fixture(scope="module")
def lion():
    """The bundled scan with vertex colours (what TripoSR writes), small enough for its cameras."""
    m = load_gso_object(paths.EXAMPLE_OBJECT, radius=0.6)
    return m.with_(vertex_colors=sample_texture(m.texture, m.uv), uv=None, texture=None)


def write_sample(folder, mesh, views=True, fmt="obj"):
    """<folder>/mesh.<fmt>, input.png (and the views file) as TripoSR's run.py (trimesh's export of
    the extracted mesh) and our run mode write them."""
    folder.mkdir(parents=True)
    rgb8 = (mesh.vertex_colors.numpy() * 255 + 0.5).astype(np.uint8)
    trimesh.Trimesh(to_triposr(mesh.vertices.numpy()), mesh.faces.numpy(), vertex_colors=rgb8,
                    process=False).export(folder / f"mesh.{fmt}")
    with torch.no_grad():
        front = render_rgba(mesh, Cameras.from_orbit([0], [0], DIST, 256, fov_y_deg=FOV), background=(0.5,) * 3)[0]
        Image.fromarray((front[..., :3].numpy() * 255 + 0.5).astype(np.uint8)).save(folder / "input.png")  # RGB
        if views:
            tiles = render_rgba(mesh, Cameras.from_orbit([0] * 4, AZ, DIST, RES, fov_y_deg=FOV))[..., :3]
            write_views(folder, tiles, [0] * 4, AZ, DIST, fov_y_deg=FOV, background=(1, 1, 1), source="test")


def compose_run(*overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        return compose("config", overrides=["backbone=triposr", "input_res=64", "output.report=false", *overrides])


def test_triposr_files_import_into_the_project_frame_and_match_their_views(tmp_path, lion):
    write_sample(tmp_path / "0", lion)
    state = triposr_backbone(TripoSRConfig(outputs=str(tmp_path), input_res=64), StageContext()).state
    assert torch.allclose(state.mesh.vertices, lion.vertices, atol=1e-5)  # TripoSR's frame undone
    # no winding change (a rotation): faces still point the scan's way
    assert (state.mesh.face_normals() * lion.face_normals()).sum(-1).mean() > 0.99
    assert state.views.images.shape == (4, RES, RES, 4) and state.input_image.shape == (64, 64, 4)
    assert state.input_image[..., 3].mean() > 0.2  # alpha recovered from the grey background
    with torch.no_grad():
        renders = render_rgba(state.mesh, state.views.cameras, background=(1, 1, 1))
    assert silhouette_iou(renders[..., 3], state.views.images[..., 3]) >= 0.98
    assert psnr(renders[..., :3], state.views.images[..., :3]) >= 25  # vertex colours
    back = np.linalg.inv(state.backbone_frame[:3, :3])
    assert np.allclose(state.mesh.vertices.double().numpy() @ state.backbone_frame[:3, :3].T,
                       to_triposr(lion.vertices.numpy()), atol=1e-5) and np.allclose(back @ back.T, np.eye(3))


def test_triposr_baked_texture_obj(tmp_path):
    """--bake-texture: xatlas.export writes an OBJ with positions, UVs and normals but no material,
    and run.py saves texture.png beside it, flipped top-to-bottom from the bake (so row 0 is v = 1,
    the usual image orientation for OBJ UVs)."""
    scan = load_gso_object(paths.EXAMPLE_OBJECT, radius=0.6)
    folder = tmp_path / "0"
    write_sample(folder, scan.with_(vertex_colors=sample_texture(scan.texture, scan.uv)), views=False)
    v, uv, f = to_triposr(scan.vertices.numpy()), scan.uv.numpy(), scan.faces.numpy() + 1
    n = scan.vertex_normals().numpy()
    lines = [f"v {a:.7f} {b:.7f} {c:.7f}" for a, b, c in v] + [f"vt {a:.7f} {b:.7f}" for a, b in uv]
    lines += [f"vn {a:.6f} {b:.6f} {c:.6f}" for a, b, c in to_triposr(n)]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in f]
    (folder / "mesh.obj").write_text("\n".join(lines) + "\n")
    Image.fromarray((scan.texture.numpy() * 255 + 0.5).astype(np.uint8)).save(folder / "texture.png")
    with torch.no_grad():
        tiles = render_rgba(scan, Cameras.from_orbit([0] * 4, AZ, DIST, RES, fov_y_deg=FOV))[..., :3]
    write_views(folder, tiles, [0] * 4, AZ, DIST, fov_y_deg=FOV, background=(1, 1, 1), source="test")
    state = triposr_backbone(TripoSRConfig(outputs=str(tmp_path), input_res=32), StageContext()).state
    assert state.mesh.texture is not None and state.mesh.vertex_colors is None
    assert torch.allclose(state.mesh.vertices, scan.vertices, atol=1e-5)
    with torch.no_grad():
        renders = render_rgba(state.mesh, state.views.cameras, background=(1, 1, 1))
    assert silhouette_iou(renders[..., 3], state.views.images[..., 3]) >= 0.98
    assert psnr(renders[..., :3], state.views.images[..., :3]) >= 30  # textured


def test_triposr_frame_marker_lands_front_top_right(tmp_path):
    marker = marker_mesh(subdivisions=3)
    write_sample(tmp_path / "0", marker, views=False, fmt="glb")  # --model-save-format glb
    mesh = triposr_backbone(TripoSRConfig(outputs=str(tmp_path), input_res=32), StageContext()).state.mesh
    for name, axis in (("front", [0, 0, 1]), ("top", [0, 1, 0]), ("plus_x", [1, 0, 0])):
        c = marker_centroid(mesh.vertices, mesh.vertex_colors, name)
        assert np.dot(c / np.linalg.norm(c), axis) > 0.95, (name, c)


def test_triposr_runs_every_applicable_enhancer(tmp_path, lion):
    write_sample(tmp_path / "0", lion)
    # geometry fits MV normal maps, which this tool does not give (left out while its registration
    # does not declare needs={"normals"})
    names = [n for n in applicable_enhancers("triposr", TripoSRConfig(outputs=str(tmp_path))) if n != "geometry"]
    assert {"unproject", "appearance", "camera_search", "fidelity", "input_mse"} <= set(names), names
    short = {**fast_settings(names), **{}}
    result = run_pipeline(compose_run(f"backbone.outputs={tmp_path}", f"enhancers=[{','.join(names)}]",
                                      *(f"{k}={v}" for k, v in short.items())))
    assert [r.name for r in result.history] == ["backbone", *names]
    assert result.state.mesh.vertex_colors is not None and torch.isfinite(result.state.mesh.vertices).all()


def test_triposr_without_views_file(tmp_path, lion):
    write_sample(tmp_path / "0", lion, views=False)
    with pytest.raises(InputError, match=r"fancy123_views\.png: not found; TripoSR saves no multiview images") as err:
        triposr_backbone(TripoSRConfig(outputs=str(tmp_path), views=True, input_res=32), StageContext())
    assert "\n" not in str(err.value)
    state = triposr_backbone(TripoSRConfig(outputs=str(tmp_path), input_res=32), StageContext()).state
    assert state.views is None
    assert provides(TripoSRConfig(outputs=str(tmp_path))) == set()
    with pytest.raises(InputError, match=r"enhancer 'appearance' needs multiview "
                                         r".*it provides MV images when .*fancy123_views\.png"):
        run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[appearance]"))
    run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[input_mse]", "enhancers.input_mse.iterations=1"))


def test_triposr_run_mode_says_what_is_missing(tmp_path, monkeypatch, lion):
    write_sample(tmp_path / "in", lion, views=False)
    picture = str(tmp_path / "in" / "input.png")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    run = dict(run=True, outputs=str(tmp_path / "out"), input=picture, input_background_removal=None)
    with pytest.raises(InputError, match=r"^TripoSR weights not found: put config\.yaml, model\.ckpt from "
                                         r"https://huggingface\.co/stabilityai/TripoSR .*backbone\.weights=DIR") as err:
        triposr_backbone(TripoSRConfig(**run), StageContext())
    assert "\n" not in str(err.value)
    weights = tmp_path / "w"
    weights.mkdir()
    (weights / "config.yaml").write_bytes(b"")
    with pytest.raises(InputError, match=r"w lacks model\.ckpt; TripoSR needs config\.yaml, model\.ckpt"):
        triposr_backbone(TripoSRConfig(**run, weights=str(weights)), StageContext())
    (weights / "model.ckpt").write_bytes(b"")
    (tmp_path / "no_code").mkdir()
    with pytest.raises(InputError, match=r"^TripoSR run mode needs the upstream code: TripoSR's code \(git clone "
                                         r"https://github\.com/VAST-AI-Research/TripoSR") as err:
        triposr_backbone(TripoSRConfig(**run, weights=str(weights), package_path=str(tmp_path / "no_code")),
                         StageContext())
    assert "\n" not in str(err.value)
    # allow_download only lets the upstream loader fetch them: without the code it stops at the same line
    with pytest.raises(InputError, match="needs the upstream code"):
        triposr_backbone(TripoSRConfig(**run, allow_download=True, package_path=str(tmp_path / "no_code")),
                         StageContext())
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("mesh.obj"))
