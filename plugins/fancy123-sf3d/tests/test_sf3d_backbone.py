"""The sf3d backbone on files laid out exactly as SF3D writes them, made by our renderer from the
bundled scan (mesh.glb with a PBR albedo + normal map as JPEGs, in SF3D's exported frame and
winding; input.png RGBA), plus a views file; frame, enhancers, run-mode and views errors."""
import io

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

pytest.importorskip("fancy123_sf3d", reason="pip install -e plugins/fancy123-sf3d")
from fancy123_sf3d import SF3DConfig, provides  # noqa: E402
from fancy123_sf3d.importer import sf3d_backbone  # noqa: E402

# SF3D's frames as its code states them, written down here independently of the plugin's
# convention table. Model frame: sf3d/utils.py (Stability-AI/stable-fast-3d) default_cond_c2w
# puts the input camera at (distance, 0, 0) with camera right = +y, up = +z, backward = +x: the
# object's front is +x, its top +z, the viewer's right +y. Export (sf3d/system.py @00c3dab, end
# of generate_mesh): tmesh.apply_transform(rotation_matrix(radians(-90), [1, 0, 0])), then
# rotation_matrix(radians(90), [0, 1, 0]), then tmesh.invert().
FRONT, TOP, RIGHT = np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
EXPORT = (trimesh.transformations.rotation_matrix(np.radians(90), [0, 1, 0])
          @ trimesh.transformations.rotation_matrix(np.radians(-90), [1, 0, 0]))
DIST, FOV, AZ = 1.6, 40.0, [0.0, 90.0, 180.0, 270.0]  # sf3d/system.py Config defaults
RES = 128


def sf3d_trimesh(mesh, visual_of):
    """The trimesh SF3D's export would write for ``mesh`` (project frame): to the model frame,
    faces as its isosurface gives them (inward: ``invert`` is what turns them outward), then the
    export's two rotations and ``invert``. ``visual_of(tm)`` sets the colours."""
    v = mesh.vertices.numpy().astype(np.float64)
    model = v[:, :1] * RIGHT + v[:, 1:2] * TOP + v[:, 2:3] * FRONT
    tm = trimesh.Trimesh(model, mesh.faces.numpy()[:, ::-1], process=False)
    visual_of(tm)
    tm.apply_transform(EXPORT)
    tm.invert()
    return tm


def jpeg(image):
    """A PIL image SF3D-style: RGB marked JPEG, which trimesh embeds as JPEG."""
    buf = io.BytesIO()
    image.convert("RGB").save(buf, format="JPEG")
    out = Image.open(io.BytesIO(buf.getvalue()))
    out.format = "JPEG"
    return out


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(paths.EXAMPLE_OBJECT, radius=0.5)


def write_sample(folder, mesh, views=True):
    """<folder>/mesh.glb and input.png as SF3D's run.py writes them (and a views file)."""
    folder.mkdir(parents=True)
    if mesh.texture is not None:
        albedo = Image.fromarray((mesh.texture.numpy() * 255 + 0.5).astype(np.uint8))
        flat = Image.new("RGB", albedo.size, (128, 128, 255))  # tangent-space "up": no bump
        material = trimesh.visual.material.PBRMaterial(baseColorTexture=jpeg(albedo), normalTexture=jpeg(flat),
                                                       roughnessFactor=0.6, metallicFactor=0.0)

        def visual_of(tm):
            tm.visual = trimesh.visual.TextureVisuals(uv=mesh.uv.numpy(), material=material)
    else:
        def visual_of(tm):
            tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=(mesh.vertex_colors.numpy() * 255).astype(np.uint8))
    sf3d_trimesh(mesh, visual_of).export(folder / "mesh.glb", include_normals=True)
    with torch.no_grad():
        front = render_rgba(mesh, Cameras.from_orbit([0], [0], DIST, 256, fov_y_deg=FOV))[0]
        Image.fromarray((front.numpy() * 255 + 0.5).astype(np.uint8), mode="RGBA").save(folder / "input.png")
        if views:
            tiles = render_rgba(mesh, Cameras.from_orbit([0] * 4, AZ, DIST, RES, fov_y_deg=FOV))[..., :3]
            write_views(folder, tiles, [0] * 4, AZ, DIST, fov_y_deg=FOV, background=(1, 1, 1), source="test")


def compose_run(*overrides):
    GlobalHydra.instance().clear()
    with initialize_config_module("fancy123.conf", version_base="1.3"):
        return compose("config", overrides=["backbone=sf3d", "input_res=64", "output.report=false", *overrides])


def test_sf3d_files_import_into_the_project_frame_and_match_their_views(tmp_path, lion):
    write_sample(tmp_path / "0", lion)
    state = sf3d_backbone(SF3DConfig(outputs=str(tmp_path), input_res=64), StageContext()).state
    assert state.mesh.texture is not None and state.mesh.texture.shape == lion.texture.shape  # the albedo
    assert torch.allclose(state.mesh.vertices, lion.vertices, atol=1e-5)  # SF3D's export undone
    assert (state.mesh.face_normals() * lion.face_normals()).sum(-1).mean() > 0.99  # outward, as written
    assert state.views.images.shape == (4, RES, RES, 4) and state.input_image.shape == (64, 64, 4)
    with torch.no_grad():
        renders = render_rgba(state.mesh, state.views.cameras, background=(1, 1, 1))
    assert silhouette_iou(renders[..., 3], state.views.images[..., 3]) >= 0.98
    assert psnr(renders[..., :3], state.views.images[..., :3]) >= 30  # textured (albedo JPEG)
    file_v = trimesh.load(tmp_path / "0" / "mesh.glb", force="mesh", process=False).vertices
    assert np.allclose(state.mesh.vertices.double().numpy() @ state.backbone_frame[:3, :3].T, file_v, atol=1e-5)


def test_sf3d_frame_marker_lands_front_top_right(tmp_path):
    write_sample(tmp_path / "0", marker_mesh(subdivisions=3), views=False)
    mesh = sf3d_backbone(SF3DConfig(outputs=str(tmp_path), input_res=32), StageContext()).state.mesh
    for name, axis in (("front", [0, 0, 1]), ("top", [0, 1, 0]), ("plus_x", [1, 0, 0])):
        c = marker_centroid(mesh.vertices, mesh.vertex_colors, name)
        assert np.dot(c / np.linalg.norm(c), axis) > 0.95, (name, c)


def test_sf3d_runs_every_applicable_enhancer(tmp_path, lion):
    write_sample(tmp_path / "0", lion)
    # geometry fits MV normal maps, which this tool does not give (left out while its registration
    # does not declare needs={"normals"})
    names = [n for n in applicable_enhancers("sf3d", SF3DConfig(outputs=str(tmp_path))) if n != "geometry"]
    assert {"unproject", "appearance", "camera_search", "fidelity", "input_mse"} <= set(names), names
    short = {**fast_settings(names), **{}}
    result = run_pipeline(compose_run(f"backbone.outputs={tmp_path}", f"enhancers=[{','.join(names)}]",
                                      *(f"{k}={v}" for k, v in short.items())))
    assert [r.name for r in result.history] == ["backbone", *names]
    assert result.state.mesh.vertex_colors is not None and torch.isfinite(result.state.mesh.vertices).all()


def test_sf3d_run_dir_inside_its_outputs_is_refused_and_the_mesh_kept(tmp_path, lion):
    """SF3D writes mesh.glb, as the run does: a run directory in SF3D's folder would replace it."""
    write_sample(tmp_path / "0", lion, views=False)
    before = (tmp_path / "0" / "mesh.glb").read_bytes()
    for run_dir in (tmp_path / "0", tmp_path / "new"):
        with pytest.raises(InputError, match="is an input folder"):
            run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[]"), out_dir=run_dir)
    assert (tmp_path / "0" / "mesh.glb").read_bytes() == before and not (tmp_path / "new").exists()


def test_sf3d_without_views_file(tmp_path, lion):
    write_sample(tmp_path / "0", lion, views=False)
    with pytest.raises(InputError, match=r"fancy123_views\.png: not found; SF3D saves no multiview images") as err:
        sf3d_backbone(SF3DConfig(outputs=str(tmp_path), views=True, input_res=32), StageContext())
    assert "\n" not in str(err.value)
    assert sf3d_backbone(SF3DConfig(outputs=str(tmp_path), input_res=32), StageContext()).state.views is None
    assert provides(SF3DConfig(outputs=str(tmp_path))) == set() and provides(SF3DConfig(run=True)) == set()
    with pytest.raises(InputError, match=r"enhancer 'unproject' needs multiview "
                                         r".*it provides MV images only from a supplied .*fancy123_views\.png"):
        run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[unproject]"))
    run_pipeline(compose_run(f"backbone.outputs={tmp_path}", "enhancers=[input_mse]", "enhancers.input_mse.iterations=1"))


def test_sf3d_run_mode_says_what_is_missing(tmp_path, monkeypatch, lion):
    write_sample(tmp_path / "in", lion, views=False)
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    run = dict(run=True, outputs=str(tmp_path / "out"), input=str(tmp_path / "in" / "input.png"))
    with pytest.raises(InputError, match=r"^SF3D weights not found: put config\.yaml, model\.safetensors from "
                                         r"https://huggingface\.co/stabilityai/stable-fast-3d .*backbone\.weights=DIR") as err:
        sf3d_backbone(SF3DConfig(**run), StageContext())
    assert "\n" not in str(err.value)
    weights = tmp_path / "w"
    weights.mkdir()
    for name in ("config.yaml", "model.safetensors"):
        (weights / name).write_bytes(b"")
    (tmp_path / "no_code").mkdir()
    with pytest.raises(InputError, match=r"^SF3D run mode needs the upstream code: SF3D's code \(git clone "
                                         r"https://github\.com/Stability-AI/stable-fast-3d") as err:
        sf3d_backbone(SF3DConfig(**run, weights=str(weights), package_path=str(tmp_path / "no_code")), StageContext())
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="needs the upstream code"):  # allow_download: still no code, no download
        sf3d_backbone(SF3DConfig(**run, allow_download=True, package_path=str(tmp_path / "no_code")), StageContext())
    assert not any((tmp_path / "out").rglob("mesh.glb"))
