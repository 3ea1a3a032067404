"""The crm plugin on files laid out exactly as CRM's run.py writes them (pixel_images.png 1 x 6
on grey 127, output3d.zip, preprocessed_image.png), rendered here from the bundled lion scan;
the frame checked with the marker object; the run-mode error paths."""
import zipfile

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

import fancy123
from fancy123.cameras import Cameras
from fancy123.components import StageContext
from fancy123.io import load_gso_object
from fancy123.io.images import merge_grid, save_image
from fancy123.paths import EXAMPLE_OBJECT
from fancy123.render import render_rgba
from fancy123.state import InputError
from fancy123.testing import (applicable_enhancers, fast_settings, marker_centroid, marker_mesh, stand_in_checkout,
                              view_match)
from fancy123_crm import CRMConfig
from fancy123_crm.importer import import_sample

GREY = (127 / 255,) * 3
# CRM's six tiles, transcribed: sampler camera_views [1, 2, 3, 4, 5, 0]
# (thu-ml/CRM@4964e36:configs/nf7_v3_SNR_rd_size_stroke.yaml) of get_camera_for_index's
# (elevation, azimuth) = 0: (0, 0), 1: (0, -90), 2: (-90, 0), 3: (0, 180), 4: (0, 90), 5: (90, 0)
# (imagedream/camera_utils.py), camera at (cos e sin a, sin e, cos e cos a), Y up; orthographic
# over [-1, 1]; 256^2 tiles. The straight-down/up tiles use elevation +-89.9 (their in-plane
# rotation is not defined by that code).
CRM_ANGLES = {0: (0, 0), 1: (0, -90), 2: (-89.9, 0), 3: (0, 180), 4: (0, 90), 5: (89.9, 0)}
TILES = [CRM_ANGLES[i] for i in (1, 2, 3, 4, 5, 0)]


# The axis map from CRM's OpenGL frame (the cameras above; front camera at +Z, up +Y, right +X)
# to the written OBJ, transcribed: convert_opengl_to_blender's flip_yz gives blender = (x, -z, y)
# (camera_utils.py), and export_mesh_wt_uv writes (x, z, -y) of blender with the faces reversed
# (model/crm/model.py); CRM's own renderer reverses the faces too (render_color_img), i.e. the
# written faces face outwards.
def project_to_obj(v: np.ndarray) -> np.ndarray:
    blender = np.stack([v[:, 0], -v[:, 2], v[:, 1]], 1)
    return np.stack([blender[:, 0], blender[:, 2], -blender[:, 1]], 1)


def _cams(res=256):
    return Cameras.from_orbit([e for e, _ in TILES], [a for _, a in TILES], 2.0, res, ortho_extent=1.0)


def _zip_obj(path, vertices, faces, **visual):
    """A textured (or vertex-coloured) OBJ with its side files, zipped as output3d.zip is."""
    tmp = path.parent / "zipsrc"
    tmp.mkdir()
    tm = trimesh.Trimesh(vertices, faces, process=False, **visual)
    tm.export(tmp / "tmpk1x2.obj")
    with zipfile.ZipFile(path, "w") as zf:
        for f in tmp.iterdir():
            zf.write(f, f.name)


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(EXAMPLE_OBJECT)


def _outdir(tmp_path, lion):
    out = tmp_path / "out" / "lion"
    out.mkdir(parents=True)
    with torch.no_grad():
        tiles = render_rgba(lion, _cams(), background=GREY)
        front = render_rgba(lion, Cameras.from_orbit([0], [0], 2.0, 256, ortho_extent=1.0), background=GREY)[0]
    save_image(merge_grid(tiles[..., :3], 1, 6), out / "pixel_images.png")
    save_image(front[..., :3], out / "preprocessed_image.png")
    _zip_obj(out / "output3d.zip", project_to_obj(lion.vertices.numpy().astype(np.float64)), lion.faces.numpy(),
             visual=trimesh.visual.TextureVisuals(uv=lion.uv.numpy(), image=Image.fromarray(
                 (lion.texture.numpy() * 255 + 0.5).astype(np.uint8))))
    return out.parent


def test_import_matches_the_tools_views(tmp_path, lion):
    state = import_sample(CRMConfig(outputs=str(_outdir(tmp_path, lion)), sample="lion", input_res=128))
    assert state.convention == "crm" and state.mesh.texture is not None
    assert state.views.images.shape == (6, 256, 256, 4)
    iou, psnr = view_match(state.mesh, state.views, background=GREY)
    assert iou >= 0.98 and psnr >= 30, (iou, psnr)
    assert state.input_image.shape == (128, 128, 4) and float(state.input_image[..., 3].mean()) > 0.1
    assert (state.mesh.face_normals() * lion.face_normals()).sum(-1).mean() > 0.99


def test_every_applicable_enhancer_runs(tmp_path, lion):
    out = _outdir(tmp_path, lion)
    names = [n for n in applicable_enhancers("crm", CRMConfig(outputs=str(out), sample="lion")) if n != "geometry"]
    assert {"unproject", "appearance", "fidelity", "camera_search", "input_mse"} <= set(names)
    result = fancy123.run(backbone="crm", enhancers=names, out_dir=None, device="cpu", progress=False, input_res=128,
                          **{"backbone.outputs": str(out), "backbone.sample": "lion"}, **fast_settings(names))
    assert [r.name for r in result.history] == ["backbone", *names]


def test_marker_lands_on_project_axes(tmp_path):
    marker = marker_mesh(subdivisions=3)
    # stated in CRM's written OBJ: front +Z, top +Y, right +X (the Blender round trip cancels)
    assert np.allclose(project_to_obj(np.eye(3)), np.eye(3))
    out = tmp_path / "m"
    out.mkdir()
    _zip_obj(out / "output3d.zip", project_to_obj(marker.vertices.numpy().astype(np.float64)), marker.faces.numpy(),
             vertex_colors=(marker.vertex_colors.numpy() * 255 + 0.5).astype(np.uint8))
    with torch.no_grad():
        tiles = render_rgba(marker, _cams(64), background=GREY)
    save_image(merge_grid(tiles[..., :3], 1, 6), out / "pixel_images.png")
    save_image(tiles[5, ..., :3], out / "preprocessed_image.png")
    state = import_sample(CRMConfig(outputs=str(out), input_res=64))
    for name, axis in (("front", 2), ("top", 1), ("plus_x", 0)):
        c = marker_centroid(state.mesh.vertices, state.mesh.vertex_colors, name)
        assert int(np.argmax(np.abs(c))) == axis and c[axis] > 0.5, (name, c)


def test_missing_or_broken_files_are_clear_errors(tmp_path):
    with pytest.raises(InputError, match="pixel_images.png: not found; CRM's run.py writes"):
        import_sample(CRMConfig(outputs=str(tmp_path)))
    (tmp_path / "pixel_images.png").write_bytes(b"")
    (tmp_path / "output3d.zip").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="output3d.zip: not a zip archive"):
        import_sample(CRMConfig(outputs=str(tmp_path)))
    # a broken OBJ inside the zip is named by the zip (the extracted copy is gone by then)
    with zipfile.ZipFile(tmp_path / "output3d.zip", "w") as zf:
        zf.writestr("mesh.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match=r"output3d.zip \(mesh.obj\): 1 vertices are NaN") as err:
        from fancy123_crm.importer import load_zipped_obj
        load_zipped_obj(tmp_path / "output3d.zip")
    assert str(tmp_path / "output3d.zip") in str(err.value)


def test_run_mode_error_paths(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))  # an empty cache: nothing is downloaded
    from fancy123_crm.runner import generate
    base = dict(outputs=str(tmp_path / "out"), input=str(tmp_path / "in.png"), run=True)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"git clone https://github.com/thu-ml/CRM") as err:
        generate(CRMConfig(package_path=str(tmp_path / "empty"), **base), StageContext())
    assert "\n" not in str(err.value)
    with stand_in_checkout(tmp_path / "CRM", ["pipelines.py", "model/__init__.py", "inference.py"]) as repo:
        with pytest.raises(InputError, match=r"CRM.pth, pixel-diffusion.pth, ccm-diffusion.pth from "
                                             r"https://huggingface.co/Zhengyi/CRM .*backbone.weights=DIR") as err:
            generate(CRMConfig(package_path=str(repo), **base), StageContext())
        assert "\n" not in str(err.value)
