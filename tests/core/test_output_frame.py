"""``output.frame=backbone``: the final mesh is written back in the backbone's own file frame and
scale (``State.backbone_frame``), with its winding; stages/ stay in the project frame."""
import numpy as np
import pytest
import torch

import fancy123
from fancy123.backbones.mesh import to_file_frame, to_project_frame
from fancy123.config import ConfigError
from fancy123.conventions import get_convention
from fancy123.io.mesh import load_mesh
from fancy123.paths import REPO_ROOT
from fancy123.state import Mesh

EX = REPO_ROOT / "examples" / "instantmesh"
FILES = {"backbone.mesh": str(EX / "meshes" / "lion.obj"), "input": str(EX / "input.png"), "input_res": 64,
         "output.report": False, "progress": False}


def _run(tmp_path, **settings):
    return fancy123.run("mesh", [], out_dir=tmp_path / "run", **{**FILES, **settings})


def _normals_agree(a: Mesh, b: Mesh) -> float:
    return float((a.face_normals() * b.face_normals()).sum(-1).mean())


def test_backbone_frame_writes_the_input_obj_back(tmp_path):
    result = _run(tmp_path, **{"output.frame": "backbone"})
    src = load_mesh(EX / "meshes" / "lion.obj")
    out = load_mesh(tmp_path / "run" / "mesh.glb")
    assert out.num_vertices == src.num_vertices
    assert torch.allclose(out.vertices, src.vertices, atol=1e-5)
    assert torch.equal(out.faces, src.faces)  # InstantMesh's mirror: the winding flipped back
    assert _normals_agree(out, src) > 0.999
    # the run itself is in the project frame, and so is the stage file
    stage = load_mesh(tmp_path / "run" / "stages" / "00_backbone.glb")
    assert torch.allclose(stage.vertices, result.state.mesh.vertices, atol=1e-6)
    assert not torch.allclose(stage.vertices, src.vertices, atol=1e-2)
    conv = get_convention("instantmesh")
    expect = np.eye(4)
    expect[:3, :3] = np.linalg.inv(conv.mesh_matrix())
    assert np.allclose(result.state.backbone_frame, expect)


def test_project_frame_is_the_default(tmp_path):
    result = _run(tmp_path)
    out = load_mesh(tmp_path / "run" / "mesh.glb")
    assert torch.allclose(out.vertices, result.state.mesh.vertices, atol=1e-6)
    assert torch.equal(out.faces, result.state.mesh.faces)


def test_a_backbone_in_the_project_frame_keeps_it(tmp_path):
    """backbone.frame=project: the file is already in the project frame, so both frames agree."""
    result = _run(tmp_path, **{"backbone.frame": "project", "output.frame": "backbone"})
    assert result.state.backbone_frame is None
    out = load_mesh(tmp_path / "run" / "mesh.glb")
    src = load_mesh(EX / "meshes" / "lion.obj")
    assert torch.allclose(out.vertices, src.vertices, atol=1e-5) and torch.equal(out.faces, src.faces)


def test_an_unknown_frame_stops_before_the_backbone(tmp_path):
    with pytest.raises(ConfigError, match="output.frame.*one of project, backbone"):
        _run(tmp_path, **{"output.frame": "file"})
    assert not (tmp_path / "run" / "mesh.glb").exists()


def test_affine_with_scale_shift_and_mirror_round_trips():
    """A backbone that rescales and recentres on import (a 4x4 with scale and shift) and whose
    file is mirrored: project -> file undoes the import exactly, winding included."""
    rng = np.random.default_rng(0)
    v = torch.tensor(rng.normal(size=(30, 3)), dtype=torch.float32)
    f = torch.tensor(rng.integers(0, 30, size=(40, 3)))
    file_mesh = Mesh(v, f)
    mirror = np.diag([1.0, 1.0, -1.0])  # file -> project (a mirror)
    scale, shift = 0.5, np.array([0.1, -0.2, 0.3])
    project = to_project_frame(file_mesh, mirror)
    project = project.with_(vertices=project.vertices * scale + torch.tensor(shift, dtype=torch.float32))
    affine = np.eye(4)  # project -> file: undo the shift and scale, then the mirror
    affine[:3, :3] = np.linalg.inv(mirror) / scale
    affine[:3, 3] = -np.linalg.inv(mirror) @ shift / scale
    back = to_file_frame(project, affine)
    assert torch.allclose(back.vertices, v, atol=1e-5)
    assert torch.equal(back.faces, f)
    assert to_file_frame(project, None) is project
