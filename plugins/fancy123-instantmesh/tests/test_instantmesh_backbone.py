"""The instantmesh plugin on files laid out exactly as InstantMesh writes them, rendered here
from the bundled lion scan (stock run.py: vertex-colour OBJ and --export_texmap; the Fancy123
paper pipeline: Y-up OBJ and <n>_normal.png), the frame checked with the marker object, and
the run-mode error paths."""
import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

import fancy123
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.io import load_gso_object
from fancy123.io.images import merge_grid, save_image
from fancy123.paths import EXAMPLE_OBJECT, REPO_ROOT
from fancy123.registry import build_registry
from fancy123.render import render_normals, render_rgba
from fancy123.state import InputError
from fancy123.testing import (applicable_enhancers, fast_settings, marker_centroid, marker_mesh, stand_in_checkout,
                              view_match)
from fancy123_instantmesh import InstantMeshConfig
from fancy123_instantmesh.importer import import_sample

NAME = "lion"


# Where the project frame's axes go in InstantMesh's internal frame, transcribed from
# TencentARC/InstantMesh@3ff94c9:src/utils/camera_util.py: cameras at (r cos e cos a,
# r cos e sin a, r sin e) with up +Z, the input at azimuth 0, i.e. the front (project +Z) is
# internal +X, the top (+Y) is +Z, and the input's right (+X) is the camera x axis Z x X = +Y.
def project_to_internal(v: np.ndarray) -> np.ndarray:
    return np.stack([v[:, 2], v[:, 0], v[:, 1]], 1)


# save_obj (InstantMesh@bbd3937:src/utils/mesh_util.py): v @ diag(1, 1, -1), faces[:, [2, 1, 0]].
def stock_obj(v_internal, faces):
    return v_internal * np.array([1.0, 1.0, -1.0]), faces[:, [2, 1, 0]]


# Fancy123@3111f3d:src/run/mesh_gen.py: new (x, y, z) = old (y, z, x); save_obj(flip_normal=False).
def fancy123_obj(v_internal, faces):
    return v_internal[:, [1, 2, 0]], faces


def _vertex_colors(mesh) -> np.ndarray:
    uv = mesh.uv * 2 - 1
    grid = torch.stack([uv[:, 0], -uv[:, 1]], -1)[None, None]
    tex = mesh.texture.permute(2, 0, 1)[None]
    c = torch.nn.functional.grid_sample(tex, grid, align_corners=False)[0, :, 0].T
    return (c.clamp(0, 1).numpy() * 255 + 0.5).astype(np.uint8)


def _write_obj(path, vertices, faces, colors):
    path.parent.mkdir(parents=True, exist_ok=True)
    tm = trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)
    path.write_text(trimesh.exchange.obj.export_obj(tm, include_color=True, include_texture=False))


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(EXAMPLE_OBJECT)


@pytest.fixture(scope="module")
def rendered(lion):
    """The lion's MV grid (640 x 960, white), its camera-space normal grid and the input picture."""
    conv = get_convention("instantmesh")
    cams = conv.mv_cameras()
    with torch.no_grad():
        views = render_rgba(lion, cams, background=conv.background)
        normals = render_normals(lion, cams, space="camera")
        inp = render_rgba(lion, conv.input_cameras(0.0, 0.0, res=256), background=(1, 1, 1))[0]
    a = inp[..., 3:]
    straight = torch.where(a > 1e-4, (inp[..., :3] - (1 - a)) / a.clamp_min(1e-4), torch.zeros_like(inp[..., :3]))
    return views, normals, torch.cat([straight.clamp(0, 1), a], -1)


def _layout(tmp_path, lion, rendered, kind: str):
    views, normals, inp = rendered
    out = tmp_path / "instant-mesh-large"
    save_image(merge_grid(views[..., :3], 3, 2), out / "images" / f"{NAME}.png")
    save_image(inp, tmp_path / "input.png")
    v_int = project_to_internal(lion.vertices.numpy().astype(np.float64))
    faces = lion.faces.numpy()
    if kind == "stock":
        v, f = stock_obj(v_int, faces)
        _write_obj(out / "meshes" / f"{NAME}.obj", v, f, _vertex_colors(lion))
    elif kind == "texmap":  # save_obj_with_mtl: the internal frame, a standard UV-textured OBJ
        tm = trimesh.Trimesh(v_int, faces, process=False, visual=trimesh.visual.TextureVisuals(
            uv=lion.uv.numpy(), image=Image.fromarray((lion.texture.numpy() * 255 + 0.5).astype(np.uint8))))
        (out / "meshes").mkdir(parents=True)
        tm.export(out / "meshes" / f"{NAME}.obj")
    else:  # the paper pipeline: Y-up OBJ, normal grid encoded n / 2 + 1/2 on a grey (zero-vector) background
        v, f = fancy123_obj(v_int, faces)
        _write_obj(out / "meshes" / f"{NAME}.obj", v, f, _vertex_colors(lion))
        save_image(merge_grid(normals * 0.5 + 0.5, 3, 2), out / "images" / f"{NAME}_normal.png")
        save_image(inp, out / "images" / f"{NAME}_input.png")
    return out


@pytest.mark.parametrize("kind", ["stock", "texmap", "fancy123"])
def test_import_matches_the_tools_views(tmp_path, lion, rendered, kind):
    out = _layout(tmp_path, lion, rendered, kind)
    inp = None if kind == "fancy123" else str(tmp_path / "input.png")
    cfg = InstantMeshConfig(outputs=str(out), sample=NAME, input=inp, input_res=128)
    state = import_sample(cfg)
    assert state.convention == ("instantmesh_fancy123" if kind == "fancy123" else "instantmesh")
    assert state.views.images.shape == (6, 320, 320, 4)
    assert (state.mesh.texture is not None) == (kind == "texmap")
    iou, psnr = view_match(state.mesh, state.views)
    assert iou >= 0.98 and psnr >= (30 if kind == "texmap" else 25), (iou, psnr)
    assert (state.mesh.face_normals() * lion.face_normals()).sum(-1).mean() > 0.99  # winding outwards
    # backbone_frame takes the project frame back to the file's vertices
    file_v = np.asarray(trimesh.load(out / "meshes" / f"{NAME}.obj", process=False, force="mesh").vertices)
    back = state.mesh.vertices.double().numpy() @ state.backbone_frame[:3, :3].T
    assert np.abs(back - file_v).max() < 1e-4
    if kind == "fancy123":
        n = state.views.normals
        fg = state.views.images[..., 3] > 0.99
        with torch.no_grad():
            world = render_normals(lion, state.views.cameras)
        assert float((n[fg] * world[fg]).sum(-1).mean()) > 0.97  # camera-space grid -> world normals
    else:
        assert state.views.normals is None


@pytest.mark.parametrize("kind", ["stock", "fancy123"])
def test_every_applicable_enhancer_runs(tmp_path, lion, rendered, kind):
    out = _layout(tmp_path, lion, rendered, kind)
    settings = {"backbone.outputs": str(out), "backbone.sample": NAME, "input_res": 128}
    if kind == "stock":
        settings["input"] = str(tmp_path / "input.png")
    cfg = InstantMeshConfig(outputs=str(out), sample=NAME)
    names = applicable_enhancers("instantmesh", cfg)
    assert {"unproject", "appearance", "fidelity", "camera_search", "input_mse"} <= set(names)
    reg = build_registry()
    if "geometry" in reg.names("enhancer"):
        if "normals" in reg.get("enhancer", "geometry").needs:
            assert ("geometry" in names) == (kind == "fancy123")  # only the paper layout has normal maps
        elif kind == "stock":
            names.remove("geometry")  # an enhancer that does not declare needs={"normals"} yet
    if kind == "fancy123":  # what this layout adds (normal maps) and one colour stage; the rest ran on stock
        names = [n for n in names if n in ("geometry", "unproject")]
    result = fancy123.run(backbone="instantmesh", enhancers=names, out_dir=None, device="cpu", progress=False,
                          **settings, **fast_settings(names))
    assert [r.name for r in result.history] == ["backbone", *names]
    assert torch.isfinite(result.state.mesh.vertices).all()


def test_marker_lands_on_project_axes(tmp_path, rendered):
    """Front, top and right of the marker written by the transcribed axis maps land on +Z, +Y, +X."""
    marker = marker_mesh(subdivisions=3)
    v_int = project_to_internal(marker.vertices.numpy().astype(np.float64))
    # stated in the tool's frames: internal front +X, top +Z, right +Y
    assert np.allclose(project_to_internal(np.eye(3)[[2, 1, 0]]), np.eye(3)[[0, 2, 1]])
    colors = (marker.vertex_colors.numpy() * 255 + 0.5).astype(np.uint8)
    for kind, write in (("stock", stock_obj), ("fancy123", fancy123_obj)):
        out = tmp_path / kind
        v, f = write(v_int, marker.faces.numpy())
        _write_obj(out / "meshes" / "m.obj", v, f, colors)
        save_image(merge_grid(rendered[0][..., :3], 3, 2), out / "images" / "m.png")
        state = import_sample(InstantMeshConfig(outputs=str(out), sample="m", layout=kind,
                                                input=str(REPO_ROOT / "examples" / "instantmesh" / "input.png"),
                                                input_res=64))
        for name, axis in (("front", 2), ("top", 1), ("plus_x", 0)):
            c = marker_centroid(state.mesh.vertices, state.mesh.vertex_colors, name)
            assert int(np.argmax(np.abs(c))) == axis and c[axis] > 0.5, (kind, name, c)
        assert (state.mesh.face_normals() * marker.face_normals()).sum(-1).mean() > 0.99


def test_bundled_example_is_the_stock_layout():
    ex = REPO_ROOT / "examples" / "instantmesh"
    state = import_sample(InstantMeshConfig(outputs=str(ex), sample="lion", input=str(ex / "input.png"), input_res=64))
    assert state.convention == "instantmesh" and state.views.normals is None
    iou, psnr = view_match(state.mesh, state.views)
    assert iou >= 0.98 and psnr >= 25


def test_missing_files_are_clear_errors(tmp_path):
    with pytest.raises(InputError, match="meshes/<sample>.obj"):
        import_sample(InstantMeshConfig(outputs=str(tmp_path), sample="x", input="in.png"))
    with pytest.raises(InputError, match="needs backbone.outputs"):
        import_sample(InstantMeshConfig(sample="x"))
    with pytest.raises(InputError, match="and backbone.sample=NAME"):
        import_sample(InstantMeshConfig(outputs=str(tmp_path)))


def test_run_mode_error_paths(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))  # an empty cache: nothing is downloaded
    from fancy123_instantmesh.runner import generate
    ctx = StageContext()
    base = dict(outputs=str(tmp_path / "out"), sample="s", input=str(REPO_ROOT / "examples" / "instantmesh" / "input.png"),
                run=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match=r"git clone https://github.com/TencentARC/InstantMesh") as err:
        generate(InstantMeshConfig(package_path=str(empty), **base), ctx)
    assert "\n" not in str(err.value)
    files = ["src/__init__.py", "src/utils/__init__.py", "src/utils/camera_util.py", "src/utils/train_util.py",
             "src/utils/mesh_util.py", "src/utils/infer_util.py", "configs/instant-mesh-large.yaml"]
    with stand_in_checkout(tmp_path / "repo", files) as repo:  # the module names only: the code is not installable
        with pytest.raises(InputError, match=r"instant_mesh_large.ckpt from https://huggingface.co/TencentARC/"
                                             r"InstantMesh .*backbone.weights=DIR") as err:
            generate(InstantMeshConfig(package_path=str(repo), **base), ctx)
        assert "\n" not in str(err.value)
        with pytest.raises(InputError, match="lacks diffusion_pytorch_model.bin"):
            generate(InstantMeshConfig(package_path=str(repo), weights=str(empty), **base), ctx)
