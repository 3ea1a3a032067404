"""The ``fidelity`` enhancer on a real scan with a distorted initial mesh (simulated backbone):
it moves the mesh toward the input view, stays smooth where per-vertex optimisation does not,
keeps colours with their vertices, and never returns a NaN mesh."""
import math

import pytest
import torch

from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.enhancers.fidelity import FidelityConfig, deform_to_input, fidelity_enhancer
from fancy123.geometry import laplacian_energy, uniform_laplacian
from fancy123.metrics.geometry import geometry_metrics
from fancy123.metrics.image import silhouette_iou
from fancy123.render import render_alpha
from fancy123.state import State

LOW = {"view_res": 128, "remesh_faces": 8000, "input_res": 256, "distort": 0.15, "blur": 0.0, "input_elevation": 20.0}
FAST = FidelityConfig(iterations=60, opt_res=128)


@pytest.fixture(scope="module")
def distorted(example_object):
    cfg = SimulatedBackboneConfig(object=str(example_object), **LOW)
    return simulated_backbone(cfg, StageContext(progress=False))


def _state(result, camera=True) -> State:
    s = result.state
    return State(input_image=s.input_image, mesh=s.mesh.clone(), convention=s.convention, views=s.views,
                 input_camera=result.eval_info["input_camera"] if camera else None)


def _input_iou(mesh, result) -> float:
    cam = result.eval_info["input_camera"]
    with torch.no_grad():
        return float(silhouette_iou(render_alpha(mesh, cam)[0], result.state.input_image[..., 3]))


def test_fidelity_moves_the_mesh_toward_the_input(distorted):
    before = _input_iou(distorted.state.mesh, distorted)
    out = fidelity_enhancer(_state(distorted), FAST, StageContext(progress=False))
    after = _input_iou(out.mesh, distorted)
    assert after > before + 0.5 * (1 - before), (before, after)  # closes half the IoU gap
    assert out.artifacts["fidelity_loss_best"] < 0.5 * out.artifacts["fidelity_loss_start"]
    assert out.artifacts["fidelity_input_coverage"] > 0.1
    assert torch.isfinite(out.mesh.vertices).all()
    assert torch.equal(out.mesh.faces, distorted.state.mesh.faces)


def test_deformation_only_keeps_each_vertex_colour(distorted):
    cfg = FidelityConfig(iterations=20, opt_res=128, unproject_input=False)
    out = fidelity_enhancer(_state(distorted), cfg, StageContext(progress=False))
    assert torch.equal(out.mesh.vertex_colors, distorted.state.mesh.vertex_colors)
    assert not torch.equal(out.mesh.vertices, distorted.state.mesh.vertices)


def test_without_a_camera_it_searches_one(distorted):
    out = fidelity_enhancer(_state(distorted, camera=False), FidelityConfig(iterations=2, opt_res=64,
                                                                            camera={"metric": "mse"}),
                            StageContext(progress=False))
    assert out.input_camera is not None and "input_elevation_found" in out.artifacts


def test_nan_stops_the_stage_with_a_finite_mesh(distorted, caplog):
    s = _state(distorted)
    s.input_image = s.input_image.clone()
    s.input_image[100:110, 100:110, :3] = math.nan
    out = fidelity_enhancer(s, FidelityConfig(iterations=10, opt_res=128, unproject_input=False),
                            StageContext(progress=False))
    assert out.artifacts["fidelity_nan_stop"] == 1.0
    assert "deformation stopped (non-finite loss at iteration 0)" in caplog.text
    assert torch.equal(out.mesh.vertices, distorted.state.mesh.vertices)  # the best finite mesh: the rest one


def test_jacobians_stay_smooth_where_per_vertex_optimisation_does_not(distorted):
    """The same loss (input view + MV silhouettes, no smoothness term for either) and the same
    Adam settings: the Poisson solve spreads every change over the surface, per-vertex steps move
    the vertices the silhouettes and textured pixels reach, each on its own."""
    mesh, cam, views = distorted.state.mesh, distorted.eval_info["input_camera"], distorted.state.views
    image = distorted.state.input_image
    out = {}
    for variables in ("jacobians", "vertices"):
        cfg = FidelityConfig(iterations=60, opt_res=128, w_laplacian=0.0, variables=variables)
        out[variables] = deform_to_input(mesh, image, cam, cfg, views=views).vertices
    lap = uniform_laplacian(mesh.faces, mesh.num_vertices)
    energy = {k: float(laplacian_energy(lap, v - mesh.vertices)) for k, v in out.items()}
    assert energy["jacobians"] < 0.1 * energy["vertices"], energy
    gt = distorted.ground_truth
    cd = {k: geometry_metrics(mesh.with_(vertices=v), gt, n=20000, seed=0)["cd"]
          for k, v in {"initial": mesh.vertices, **out}.items()}
    assert cd["jacobians"] < 0.8 * cd["initial"], cd
    assert cd["jacobians"] < cd["vertices"], cd


def test_zero_area_faces_deform_without_nan(distorted):
    """Remeshed and scanned meshes carry zero-area faces (coincident or collinear corners), whose
    gradient libigl leaves non-finite; the deformation must run on them all the same."""
    s = _state(distorted)
    m = s.mesh
    f = m.faces
    n = m.num_vertices
    dup = m.vertices[f[:50, 0]]  # 50 new vertices, each on a vertex of the mesh
    faces = torch.cat([f, torch.stack([f[:50, 0], torch.arange(n, n + 50), f[:50, 1]], 1)])
    colors = torch.cat([m.vertex_colors, m.vertex_colors[f[:50, 0]]])
    s.mesh = m.with_(vertices=torch.cat([m.vertices, dup]), faces=faces, vertex_colors=colors)
    out = fidelity_enhancer(s, FidelityConfig(iterations=10, opt_res=128), StageContext(progress=False))
    assert out.artifacts["fidelity_nan_stop"] == 0.0
    assert out.artifacts["fidelity_loss_best"] < out.artifacts["fidelity_loss_start"]
    assert torch.isfinite(out.mesh.vertices).all()
    moved = out.mesh.vertices
    assert float((moved[n:] - moved[f[:50, 0]]).norm(dim=1).max()) < 0.01  # they stay on their vertex
