"""The simulated backbone on the bundled scan, at low resolution."""
import numpy as np
import pytest
import torch
from fancy123.backbones import defects
from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import RunResult, StageContext
from fancy123.config import ConfigError, validate
from fancy123.conventions import get_convention
from fancy123.io.mesh import load_gso_object
from fancy123.metrics.image import psnr, silhouette_iou
from fancy123.render import render_rgba
from fancy123.state import InputError

SMALL = dict(remesh_faces=3000, view_res=64, input_res=64)


def run(**params) -> RunResult:
    return simulated_backbone(SimulatedBackboneConfig(**{**SMALL, **params}), StageContext())


@pytest.fixture(scope="module")
def default_small():
    return run()


def test_outputs_and_frame_facts(default_small):
    out = default_small
    s = out.state
    assert s.input_camera is None and s.convention == "instantmesh"
    assert s.input_image.shape == (64, 64, 4)
    assert s.views.images.shape == (6, 64, 64, 4) and s.views.normals.shape == (6, 64, 64, 3)
    assert s.mesh.vertex_colors.shape == (s.mesh.num_vertices, 3)
    assert 2000 < s.mesh.num_faces < 4500  # near remesh_faces
    s.mesh.validate("simulated")
    cam = out.eval_info["input_camera"]
    assert torch.allclose(cam.centers[0], torch.tensor([0.0, 0.0, 4.0]), atol=1e-5)
    assert out.ground_truth.texture is not None


def test_deterministic_per_seed(default_small):
    again = run()
    a, b = default_small.state, again.state
    assert torch.equal(a.views.images, b.views.images)
    assert torch.equal(a.views.normals, b.views.normals)
    assert torch.equal(a.mesh.vertices, b.mesh.vertices)
    assert torch.equal(a.mesh.vertex_colors, b.mesh.vertex_colors)
    other = run(seed=1)
    assert not torch.allclose(a.views.images, other.state.views.images)
    assert not torch.allclose(a.mesh.vertices, other.state.mesh.vertices)
    assert torch.equal(a.input_image, other.state.input_image)  # the input stays clean


def test_warp_rms_matches_request(default_small):
    disp = default_small.eval_info["mv_warp_fields"]
    rms = disp.square().sum(-1).mean((1, 2)).sqrt()
    assert torch.allclose(rms, torch.full((6,), 3.0), rtol=1e-4)
    # independent per view; smooth: neighbouring pixels move alike (no folds even at 64 px)
    assert not torch.allclose(disp[0], disp[1])
    assert (disp[:, 1:] - disp[:, :-1]).abs().max() < 1.0
    # images and normals were warped by the same field
    clean = run(mv_warp_px=0)
    warped = defects.warp_images(clean.state.views.images, disp).clamp(0, 1)
    assert torch.allclose(default_small.state.views.images, warped, atol=1e-6)
    assert not torch.allclose(clean.state.views.images, warped, atol=1e-2)
    nfg = default_small.state.views.normals.norm(dim=-1) > 0.5
    afg = default_small.state.views.images[..., 3] > 0.5
    assert (nfg == afg).float().mean() > 0.97


def test_warp_rms_measured_on_a_shifted_ramp():
    # a ramp image warped by the field reads back the field's x displacement
    gen = torch.Generator().manual_seed(3)
    disp = defects.smooth_warp_fields(2, (48, 48), 2.5, 4, gen)
    ramp = (torch.arange(48.0) + 0.5).expand(2, 48, 48)[..., None]
    out = defects.warp_images(ramp, disp)[..., 0]
    inner = (slice(None), slice(8, -8), slice(8, -8))
    assert torch.allclose(out[inner] - ramp[..., 0][inner], disp[..., 0][inner], atol=1e-3)


def test_distortion_changes_geometry_as_expected():
    flat = run(distort=0.0, blur=0.0)
    bent = run(distort=0.1, blur=0.0)
    v0 = flat.state.mesh.vertices
    v1 = bent.state.mesh.vertices
    assert torch.equal(flat.state.mesh.faces, bent.state.mesh.faces)  # same triangulation
    assert torch.equal(v0, flat.eval_info["undistorted_vertices"])
    d = (v1 - v0).norm(dim=-1)
    assert 0.02 < float(d.square().mean().sqrt()) < 0.2
    assert float(d.max()) < 0.25
    assert torch.equal(flat.state.mesh.vertex_colors, bent.state.mesh.vertex_colors)  # colours before
    # squeezed across the view: the bulk (middle) of the x extent shrinks
    q0 = torch.quantile(v0[:, 0], torch.tensor([0.1, 0.9]))
    q1 = torch.quantile(v1[:, 0], torch.tensor([0.1, 0.9]))
    assert (q1[1] - q1[0]) < 0.97 * (q0[1] - q0[0])
    # the silhouette at the input camera no longer matches the ground truth as well
    cam = flat.eval_info["input_camera"]
    gt_a = render_rgba(flat.ground_truth, cam)[..., 3]
    assert silhouette_iou(render_rgba(bent.state.mesh, cam)[..., 3], gt_a) < \
        silhouette_iou(render_rgba(flat.state.mesh, cam)[..., 3], gt_a) - 0.03


def test_blur_low_passes_colours():
    sharp = run(distort=0.0, blur=0.0).state.mesh
    soft = run(distort=0.0, blur=0.05).state.mesh
    assert torch.equal(sharp.vertices, soft.vertices)
    assert soft.vertex_colors.std(0).mean() < 0.9 * sharp.vertex_colors.std(0).mean()
    assert torch.allclose(soft.vertex_colors.mean(0), sharp.vertex_colors.mean(0), atol=0.02)


def test_zero_defects_reproduce_ground_truth():
    out = run(mv_warp_px=0, distort=0, blur=0, remesh_faces=20000, view_res=96, input_res=96)
    cams = out.state.views.cameras
    with torch.no_grad():
        mesh_r = render_rgba(out.state.mesh, cams)
        gt_r = render_rgba(out.ground_truth, cams)
    assert psnr(mesh_r[..., :3], gt_r[..., :3]) > 25.0
    assert silhouette_iou(mesh_r[..., 3], gt_r[..., 3]) > 0.97


def test_input_camera_sees_the_object_from_plus_z(example_object, default_small):
    # the input render equals the original (GT-frame) object seen from azimuth -30
    conv = get_convention("instantmesh")
    original = load_gso_object(example_object)
    with torch.no_grad():
        seen = render_rgba(original, conv.input_cameras(0.0, -30.0, res=64))[0]
        front = render_rgba(original, conv.input_cameras(0.0, 0.0, res=64))[0]
    img = default_small.state.input_image
    assert psnr(img[None, ..., :3], seen[None, ..., :3]) > 35
    assert psnr(img[None, ..., :3], front[None, ..., :3]) < 25
    # the rotated ground truth, seen from +Z, is that same picture
    gt = default_small.ground_truth
    assert psnr(render_rgba(gt, conv.input_cameras(0.0, 0.0, res=64))[..., :3], seen[None, ..., :3]) > 35
    assert np.isclose(float(torch.linalg.det(default_small.eval_info["frame_rotation"])), 1.0, atol=1e-5)


def test_relative_elevation_tilts_the_input_to_zero():
    # a convention with relative elevation: the input camera ends at elevation 0 as well
    from dataclasses import replace

    from fancy123.backbones.simulated import input_frame_rotation

    conv = replace(get_convention("instantmesh"), elevation_absolute=False)
    rot = input_frame_rotation(conv, 20.0, -30.0)
    cam = conv.input_cameras(20.0, -30.0, res=8)
    assert torch.allclose(cam.centers[0] @ rot.T, torch.tensor([0.0, 0.0, 4.0]), atol=1e-5)
    up = torch.tensor([0.0, 1.0, 0.0]) @ rot.T
    assert up[1] > 0.9  # no roll


def test_bad_parameters_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        run(object=str(tmp_path / "missing"))
    for key, value, accepts in (("distort", 0.5, "< 0.5"), ("distort", -0.1, ">= 0"), ("remesh_faces", 50, ">= 100"),
                                ("mv_warp_px", float("nan"), "finite"), ("view_res", 8, ">= 16")):
        with pytest.raises(ConfigError, match=f"^backbone.{key}=.*: must be .*{accepts}"):
            validate({key: value}, SimulatedBackboneConfig, "backbone")
