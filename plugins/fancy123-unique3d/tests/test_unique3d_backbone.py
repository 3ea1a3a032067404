"""The unique3d plugin on a GLB written exactly as Unique3D's app writes it (scale 0.675, linear
vertex colours), rendered here from the bundled lion scan, plus the views file the adapter's run
mode writes; the frame checked with the marker object; geometry refused; the run-mode errors."""
import numpy as np
import pytest
import torch
import trimesh

import fancy123
from fancy123.backbones.views_file import write_views
from fancy123.cameras import Cameras
from fancy123.components import StageContext
from fancy123.io import load_gso_object
from fancy123.io.images import save_image
from fancy123.paths import EXAMPLE_OBJECT
from fancy123.pipeline import check_applicable
from fancy123.registry import Component, build_registry
from fancy123.render import render_rgba
from fancy123.state import InputError
from fancy123.testing import (applicable_enhancers, fast_settings, marker_centroid, marker_mesh, stand_in_checkout,
                              straight_rgba, texture_vertex_colors, view_match)
from fancy123_unique3d import Unique3DConfig
from fancy123_unique3d.convention import srgb_to_linear
from fancy123_unique3d.importer import import_sample


# The reconstruction frame -> the GLB, transcribed (AiuniAI/Unique3D@a4f4ad2): generate3dv2
# scales by 1.35 / 2 and negates x and z (app/gradio_3dgen.py); save_py3dmesh_with_trimesh_fast
# negates x and z again for .glb (scripts/utils.py). The reconstruction frame has the front
# (azimuth-0 camera of look_at_view_transform) at +Z, Y up, azimuth 90 at +X
# (scripts/project_mesh.py get_cameras_list), i.e. the project frame's axes.
def project_to_glb(v: np.ndarray) -> np.ndarray:
    v = v / 2 * 1.35
    v[:, [0, 2]] = -v[:, [0, 2]]  # generate3dv2
    v[:, [0, 2]] = -v[:, [0, 2]]  # save_py3dmesh_with_trimesh_fast ("rotate 180 along +Y")
    return v


# Views: orthographic over [-1, 1] of the reconstruction frame (get_cameras_list(..., focal=1)),
# azimuth 0/90/180/270, 256^2 on white (run_mvprediction), so extent 0.675 in the GLB's units.
AZIM, EXTENT, DIST = (0, 90, 180, 270), 1.35 / 2, 2.0


def _cams(res):
    return Cameras.from_orbit([0, 0, 0, 0], AZIM, DIST, res, ortho_extent=EXTENT)


def _write_glb(path, vertices, faces, srgb_colors):
    lin = (srgb_to_linear(srgb_colors) * 255 + 0.5).astype(np.uint8)  # srgb_to_linear before export
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(vertices, faces, vertex_colors=lin, process=False).export(path)


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(EXAMPLE_OBJECT)


def _sample(tmp_path, lion, views=True):
    folder = tmp_path / "out" / "lion"
    _write_glb(folder / "generated_1718000000.glb", project_to_glb(lion.vertices.numpy().astype(np.float64)),
               lion.faces.numpy(), texture_vertex_colors(lion).numpy())
    scaled = lion.with_(vertices=lion.vertices * EXTENT)
    with torch.no_grad():
        tiles = render_rgba(scaled, _cams(256))
    if views:
        write_views(folder, tiles[..., :3], [0, 0, 0, 0], AZIM, DIST, ortho_extent=EXTENT, source="test")
    save_image(straight_rgba(tiles[0]), tmp_path / "input.png")
    return tmp_path / "out"


def test_import_matches_the_views_in_srgb(tmp_path, lion):
    out = _sample(tmp_path, lion)
    state = import_sample(Unique3DConfig(outputs=str(out), sample="lion", input=str(tmp_path / "input.png"),
                                         input_res=128))
    assert state.convention == "unique3d" and state.views.images.shape == (4, 256, 256, 4)
    iou, psnr = view_match(state.mesh, state.views)
    assert iou >= 0.98 and psnr >= 25, (iou, psnr)
    # the colours were linear in the file: read as they are they would be far darker
    raw = state.mesh.with_(vertex_colors=torch.as_tensor(srgb_to_linear(state.mesh.vertex_colors.numpy()),
                                                         dtype=torch.float32))
    assert view_match(raw, state.views)[1] < psnr - 5
    assert np.allclose(state.backbone_frame, np.eye(4))


def test_every_applicable_enhancer_runs_and_geometry_is_refused(tmp_path, lion):
    out = _sample(tmp_path, lion)
    cfg = Unique3DConfig(outputs=str(out), sample="lion")
    names = applicable_enhancers("unique3d", cfg)
    assert "geometry" not in names
    assert {"unproject", "appearance", "fidelity", "camera_search", "input_mse"} <= set(names)
    result = fancy123.run(backbone="unique3d", enhancers=names, out_dir=None, device="cpu", progress=False,
                          input=str(tmp_path / "input.png"), input_res=128,
                          **{"backbone.outputs": str(out), "backbone.sample": "lion"}, **fast_settings(names))
    assert [r.name for r in result.history] == ["backbone", *names]
    reg = build_registry()
    geometry = reg.get("enhancer", "geometry") if "geometry" in reg.names("enhancer") else \
        Component("geometry", "enhancer", None, "test", "runtime", needs=frozenset({"normals"}))
    with pytest.raises(InputError, match="enhancer 'geometry' does not apply to backbone 'unique3d': Unique3D "
                                         "already refines its geometry"):
        check_applicable(reg.get("backbone", "unique3d"), cfg, [("geometry", geometry)])


def test_without_the_views_file(tmp_path, lion):
    out = _sample(tmp_path, lion, views=False)
    cfg = Unique3DConfig(outputs=str(out), sample="lion", input=str(tmp_path / "input.png"), input_res=64)
    assert import_sample(cfg).views is None
    names = applicable_enhancers("unique3d", cfg)
    assert "appearance" not in names and "unproject" not in names and "fidelity" in names
    with pytest.raises(InputError, match=r"fancy123_views.png: not found; Unique3D saves no multiview images"):
        import_sample(Unique3DConfig(outputs=str(out), sample="lion", input=cfg.input, views=True))
    with pytest.raises(InputError, match="holds 0 .glb files"):
        import_sample(Unique3DConfig(outputs=str(tmp_path), sample="", input=cfg.input))


def test_marker_lands_on_project_axes(tmp_path):
    marker = marker_mesh(subdivisions=3)
    # stated in the GLB's frame: front +Z, top +Y, right +X (the two x/z negations cancel)
    assert np.allclose(project_to_glb(np.eye(3)), np.eye(3) * 0.675)
    folder = tmp_path / "m"
    _write_glb(folder / "generated_1.glb", project_to_glb(marker.vertices.numpy().astype(np.float64)),
               marker.faces.numpy(), marker.vertex_colors.numpy())
    with torch.no_grad():
        inp = render_rgba(marker, _cams(64)[0])[0]
    save_image(straight_rgba(inp), tmp_path / "in.png")
    state = import_sample(Unique3DConfig(outputs=str(tmp_path), sample="m", input=str(tmp_path / "in.png"),
                                         input_res=64))
    for name, axis in (("front", 2), ("top", 1), ("plus_x", 0)):
        c = marker_centroid(state.mesh.vertices, state.mesh.vertex_colors, name)
        assert int(np.argmax(np.abs(c))) == axis and c[axis] > 0.3, (name, c)
    assert (state.mesh.face_normals() * marker.face_normals()).sum(-1).mean() > 0.99


def test_run_mode_error_paths(tmp_path):
    from fancy123_unique3d.runner import generate
    base = dict(outputs=str(tmp_path / "out"), sample="s", input=str(tmp_path / "in.png"), run=True)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"git clone https://github.com/AiuniAI/Unique3D") as err:
        generate(Unique3DConfig(package_path=str(tmp_path / "empty"), **base), StageContext())
    assert "\n" not in str(err.value)
    with stand_in_checkout(tmp_path / "Unique3D", ["scripts/__init__.py", "scripts/utils.py"]) as repo:
        with pytest.raises(InputError, match=r"Unique3D weights not found: .*ckpt lacks controlnet-tile, .* extract "
                                             r"the ckpt/ folder of https://huggingface.co/spaces/Wuvin/Unique3D") as err:
            generate(Unique3DConfig(package_path=str(repo), **base), StageContext())
        assert "\n" not in str(err.value)
