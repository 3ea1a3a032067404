"""Reading what users hand in: OBJ text in any encoding, scenes of mixed parts, large pictures
(reduced as uint8), and background removal with a real (tiny) ONNX model through onnxruntime."""
import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from fancy123.io import load_mesh
from fancy123.io import segmentation
from fancy123.io.images import load_input_image, read_image, recenter
from fancy123.state import InputError

TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


@pytest.mark.parametrize("encoding", ["latin-1", "cp1252", "utf-8-sig", "utf-16"])
def test_obj_text_in_any_encoding(tmp_path, encoding):
    text = "# modèle exporté — café\no caf\u00e9\n" + TRI
    data = text.encode(encoding, errors="replace") if encoding != "utf-16" else None
    if data is None:  # UTF-16 is no OBJ encoding trimesh or any exporter writes: a one-line refusal
        (tmp_path / "m.obj").write_bytes(text.encode("utf-16"))
        with pytest.raises(InputError, match="m.obj"):
            load_mesh(tmp_path / "m.obj")
        return
    (tmp_path / "m.obj").write_bytes(data)
    mesh = load_mesh(tmp_path / "m.obj")
    assert mesh.num_faces == 1 and mesh.num_vertices == 3


def test_latin1_mtl_and_its_texture(tmp_path):
    Image.fromarray(np.full((8, 8, 3), (10, 200, 30), np.uint8)).save(tmp_path / "tex.png")
    (tmp_path / "m.mtl").write_bytes("# matériau\nnewmtl m\nmap_Kd tex.png\n".encode("latin-1"))
    (tmp_path / "m.obj").write_text("mtllib m.mtl\n" + TRI[:-8] + "vt 0 0\nvt 1 0\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\n")
    mesh = load_mesh(tmp_path / "m.obj")
    assert mesh.texture is not None and torch.allclose(mesh.texture[0, 0], torch.tensor([10, 200, 30]) / 255.0)


def test_glb_scene_mixing_textured_and_vertex_coloured_parts_keeps_both_colours(tmp_path):
    box = trimesh.creation.box()
    box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=np.tile([0, 255, 0, 255], (len(box.vertices), 1)))
    ball = trimesh.creation.icosphere(subdivisions=1)
    ball.apply_translation([3, 0, 0])
    tex = Image.fromarray(np.full((8, 8, 3), (200, 10, 10), np.uint8))
    ball.visual = trimesh.visual.TextureVisuals(uv=np.full((len(ball.vertices), 2), 0.5), image=tex)
    trimesh.Scene([box, ball]).export(tmp_path / "mix.glb")
    mesh = load_mesh(tmp_path / "mix.glb")
    assert mesh.vertex_colors is not None and mesh.num_faces == len(box.faces) + len(ball.faces)
    right = mesh.vertices[:, 0] > 1.5  # the ball's vertices: the texture's red; the box's: green
    assert torch.allclose(mesh.vertex_colors[right], torch.tensor([200, 10, 10]) / 255.0, atol=1 / 255)
    assert torch.allclose(mesh.vertex_colors[~right], torch.tensor([0.0, 1.0, 0.0]), atol=1 / 255)


def _object_picture(path, side, box):
    rgba = np.zeros((side, side, 4), np.uint8)
    y0, y1, x0, x1 = box
    yy, xx = np.mgrid[y0:y1, x0:x1]
    rgba[y0:y1, x0:x1, 0] = (yy * 255 // side).astype(np.uint8)
    rgba[y0:y1, x0:x1, 1] = (xx * 255 // side).astype(np.uint8)
    rgba[y0:y1, x0:x1, 2:] = 255
    Image.fromarray(rgba).save(path)
    return path


def test_large_picture_is_reduced_like_the_full_size_float_path(tmp_path):
    side = 2400
    path = _object_picture(tmp_path / "big.png", side, (300, 2100, 700, 1500))
    fast = load_input_image(path, res=128)
    full = recenter(read_image(path), 0.85, 128)  # the full-size float path it replaces
    assert fast.shape == full.shape == (128, 128, 4)

    def premultiplied(x):  # colour where alpha is ~0 is undefined: compare premultiplied
        return torch.cat([x[..., :3] * x[..., 3:], x[..., 3:]], -1)
    assert (premultiplied(fast) - premultiplied(full)).abs().mean() < 5e-3  # edges: area average vs point samples
    assert torch.equal(fast[..., 3] > 0.5, full[..., 3] > 0.5)  # the same silhouette, not shifted


def test_small_picture_is_recentred_exactly_as_before(tmp_path):
    path = _object_picture(tmp_path / "small.png", 200, (20, 90, 120, 180))
    assert torch.allclose(load_input_image(path, res=64), recenter(read_image(path), 0.85, 64), atol=1e-5)


def tiny_segmentation_model(path, side=32):
    """An ONNX model in u2net's interface: (1, 3, side, side) in, (1, 1, side, side) probability
    out — the sigmoid of the channel mean, so bright pixels are foreground."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper
    inp = helper.make_tensor_value_info("input.1", TensorProto.FLOAT, [1, 3, side, side])
    out = helper.make_tensor_value_info("d0", TensorProto.FLOAT, [1, 1, side, side])
    nodes = [helper.make_node("ReduceMean", ["input.1"], ["mean"], axes=[1], keepdims=1),
             helper.make_node("Sigmoid", ["mean"], ["d0"])]
    model = helper.make_model(helper.make_graph(nodes, "tiny_u2net", [inp], [out]),
                              opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def test_background_removal_runs_a_local_onnx_model(tmp_path):
    model = tiny_segmentation_model(tmp_path / "u2net.onnx")
    rgb = np.full((96, 128, 3), 10, np.uint8)
    rgb[20:70, 40:100] = (240, 230, 220)  # a bright object on a dark background
    Image.fromarray(rgb).save(tmp_path / "photo.png")
    img = load_input_image(tmp_path / "photo.png", res=64, background_removal="rembg", background_model=str(model),
                           recentre=False)
    assert img.shape == (96, 128, 4)
    assert img[45, 70, 3] > 0.9 and img[5, 5, 3] < 0.1 and img[90, 120, 3] < 0.1
    assert torch.allclose(img[45, 70, :3], torch.tensor([240, 230, 220]) / 255.0, atol=1e-6)  # colour kept


def test_background_model_comes_from_rembgs_cache_or_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("U2NET_HOME", str(tmp_path))
    with pytest.raises(InputError, match=f"needs the model file {tmp_path / 'u2net.onnx'}.*nothing is downloaded"):
        segmentation.model_path("rembg")
    tiny_segmentation_model(tmp_path / "u2net.onnx")
    assert segmentation.model_path("rembg") == tmp_path / "u2net.onnx"
