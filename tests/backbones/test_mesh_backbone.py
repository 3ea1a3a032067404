"""The `mesh` backbone on files laid out exactly as InstantMesh writes them (examples/instantmesh,
made by examples/make_instantmesh_example.py from the bundled scan)."""
import subprocess
import sys

import torch
import trimesh
import pytest

from fancy123.backbones.config import MeshBackboneConfig
from fancy123.backbones.mesh import mesh_backbone
from fancy123.components import StageContext
from fancy123.io import load_gso_object
from fancy123.metrics.image import psnr
from fancy123.paths import REPO_ROOT
from fancy123.render import render_rgba

EX = REPO_ROOT / "examples" / "instantmesh"


def _cfg(**kw):
    return MeshBackboneConfig(**{"mesh": str(EX / "meshes" / "lion.obj"), "views": str(EX / "images" / "lion.png"),
                                 "input": str(EX / "input.png"), "input_res": 256, **kw})


def test_instantmesh_files_land_in_the_project_frame(example_object):
    out = mesh_backbone(_cfg(), StageContext())
    gt = load_gso_object(example_object)
    state = out.state
    assert state.mesh.num_faces == gt.num_faces
    assert torch.allclose(state.mesh.vertices, gt.vertices, atol=1e-5)  # mirror undone
    # Winding: after the frame change faces point outwards again (same normals as the scan).
    assert (state.mesh.face_normals() * gt.face_normals()).sum(-1).mean() > 0.99
    assert state.views.images.shape == (6, 320, 320, 4)
    # Rendering the loaded mesh at the convention's cameras reproduces the MV tiles.
    with torch.no_grad():
        renders = render_rgba(state.mesh, state.views.cameras, background=(1, 1, 1))
    assert psnr(renders[..., :3], state.views.images[..., :3]) > 28
    assert state.input_image.shape == (256, 256, 4)


@pytest.mark.slow
def test_cli_mesh_backbone_writes_glb_and_report(tmp_path):
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "fancy123.cli", "backbone=mesh",
                          f"backbone.mesh={EX / 'meshes' / 'lion.obj'}", f"backbone.views={EX / 'images' / 'lion.png'}",
                          f"input={EX / 'input.png'}", "enhancers=[]", "output.report_res=64", f"hydra.run.dir={run}"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    tm = trimesh.load(run / "mesh.glb", force="mesh")
    assert tm.visual.kind == "vertex" and len(tm.faces) > 1000
    assert (run / "stages" / "00_backbone.glb").exists()
    assert (run / "report.png").exists() and (run / "config.resolved.yaml").exists()
