import shutil

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from fancy123.conventions import get_convention
from fancy123.io import load_gso_object, load_mesh, save_mesh
from fancy123.io.images import load_input_image, load_mv_views, merge_grid, recenter, split_grid
from fancy123.state import InputError, Mesh


def test_gso_object_loads_textured_in_project_frame(example_object):
    mesh = load_gso_object(example_object)
    assert mesh.texture is not None and mesh.texture.shape[-1] == 3
    assert mesh.uv.shape == (mesh.num_vertices, 2)
    assert torch.isclose(mesh.vertices.norm(dim=-1).max(), torch.tensor(1.0), atol=1e-5)
    # GSO scans are Z up; after loading the scan's up axis is +Y: the object rests at its lowest y.
    raw = trimesh.load(example_object / "model.obj", process=False)
    assert np.isclose(np.ptp(raw.vertices[:, 2]) / np.ptp(raw.vertices[:, 0]),
                      float(np.ptp(mesh.vertices[:, 1].numpy()) / np.ptp(mesh.vertices[:, 0].numpy())), rtol=1e-4)


def test_broken_mtl_falls_back_to_texture_png(example_object, tmp_path):
    obj_dir = tmp_path / "obj"
    shutil.copytree(example_object, obj_dir)
    mtl = obj_dir / "material.mtl"
    mtl.write_text(mtl.read_text().replace("\n", " "))  # newlines stripped, as in the raw conversion
    mesh = load_mesh(obj_dir / "model.obj")
    assert mesh.texture is not None and mesh.texture.shape == (256, 256, 3)
    (obj_dir / "texture.png").unlink()
    with pytest.raises(InputError, match="texture"):
        load_mesh(obj_dir / "model.obj")


@pytest.mark.parametrize("suffix", [".glb", ".ply", ".obj"])
def test_write_read_roundtrip_vertex_colours(tmp_path, suffix):
    tm = trimesh.creation.icosphere(subdivisions=2)
    colors = torch.rand(len(tm.vertices), 3)
    mesh = Mesh(torch.tensor(tm.vertices, dtype=torch.float32), torch.tensor(tm.faces), colors)
    path = save_mesh(mesh, tmp_path / f"m{suffix}")
    back = load_mesh(path)
    assert back.num_faces == mesh.num_faces
    assert back.vertex_colors is not None
    assert torch.allclose(back.vertex_colors, colors, atol=1 / 255 + 1e-6)
    assert not list(tmp_path.glob("*.part"))


def test_bad_meshes_give_clear_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_mesh(tmp_path / "missing.obj")
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(InputError, match="empty.obj"):
        load_mesh(tmp_path / "empty.obj")
    (tmp_path / "garbage.glb").write_bytes(b"\x00\x01 not a glb")
    with pytest.raises(InputError, match="garbage.glb"):
        load_mesh(tmp_path / "garbage.glb")
    (tmp_path / "range.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(InputError, match="range"):
        load_mesh(tmp_path / "range.obj")
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="NaN"):
        load_mesh(tmp_path / "nan.obj")
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="zero area"):
        load_mesh(tmp_path / "flat.obj")


def test_failed_write_leaves_no_file(tmp_path):
    bad = Mesh(torch.tensor([[0.0, 0, 0], [1, 0, 0], [float("nan"), 1, 0]]), torch.tensor([[0, 1, 2]]))
    with pytest.raises(InputError):
        save_mesh(bad, tmp_path / "out.glb")
    assert not list(tmp_path.iterdir())


def test_grid_split_merge_roundtrip():
    tiles = torch.rand(6, 8, 8, 4)
    grid = merge_grid(tiles, 3, 2)
    assert grid.shape == (24, 16, 4)
    assert torch.equal(grid[8:16, 8:16], tiles[3])  # row-major: row 1, column 1 is tile 3
    assert torch.equal(split_grid(grid, 3, 2), tiles)


def test_instantmesh_grid_layout_and_wrong_size(tmp_path):
    conv = get_convention("instantmesh")
    rgb = np.full((960, 640, 3), 255, np.uint8)
    for r in range(3):
        for c in range(2):  # an object in every tile, at a place that names the tile
            y, x = r * 320 + 40 + 40 * (2 * r + c), c * 320 + 100
            rgb[y:y + 30, x:x + 30] = (200, 30, 30)
    Image.fromarray(rgb).save(tmp_path / "grid.png")
    views = load_mv_views(tmp_path / "grid.png", conv)
    assert views.shape == (6, 320, 320, 4)
    # row-major tiles: tile 3 is row 1, column 1, its object 3 * 40 px below tile 0's
    assert views[3, 40 + 120 + 15, 115, 3] == 1 and views[3, 40 + 15, 115, 3] == 0 and views[0, 55, 115, 3] == 1
    Image.fromarray(rgb[:900]).save(tmp_path / "short.png")
    with pytest.raises(InputError, match="640 wide x 960 high"):
        load_mv_views(tmp_path / "short.png", conv)
    folder = tmp_path / "views"
    folder.mkdir()
    for i in range(4):
        Image.fromarray(rgb[:320, :320]).save(folder / f"{i}.png")
    with pytest.raises(InputError, match="4 view images but convention 'instantmesh' has 6"):
        load_mv_views(folder, conv)


def test_input_image_needs_alpha_and_is_recentred(tmp_path):
    rgb = np.full((100, 200, 3), 255, np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    with pytest.raises(InputError, match="no alpha"):
        load_input_image(tmp_path / "rgb.png")
    rgba = np.zeros((100, 200, 4), np.uint8)
    rgba[20:40, 150:190] = (10, 200, 10, 255)
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    img = load_input_image(tmp_path / "rgba.png", res=64, foreground_ratio=0.5)
    ys, xs = torch.nonzero(img[..., 3] > 0.5, as_tuple=True)
    assert abs((xs.max() - xs.min() + 1).item() - 32) <= 1  # the long side spans half the image
    assert abs((ys.float().mean() - 31.5).item()) < 1 and abs((xs.float().mean() - 31.5).item()) < 1
    assert torch.allclose(img[32, 32, :3], torch.tensor([10, 200, 10]) / 255.0, atol=1e-3)
    Image.fromarray(np.zeros((10, 10, 4), np.uint8)).save(tmp_path / "empty.png")
    with pytest.raises(InputError, match="empty"):
        load_input_image(tmp_path / "empty.png")
