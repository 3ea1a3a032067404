"""Absolute-azimuth conventions: the simulated backbone keeps the input camera's azimuth in its
frame (there is an azimuth to find), its squeeze stays across the input view, and the
evaluation's 24 views stay relative to the input view."""
from dataclasses import replace

import numpy as np
import torch

from fancy123.backbones import defects
from fancy123.backbones.simulated import _distort_across_input, rotation_about_y, simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import INSTANTMESH
from fancy123.eval.protocol import camera_azimuth, camera_elevation, protocol_cameras
from fancy123.io.mesh import load_gso_object
from fancy123.metrics.image import psnr
from fancy123.render import render_rgba
from fancy123.testing import registered_conventions

SMALL = dict(remesh_faces=3000, view_res=64, input_res=64)
# LGM-like (absolute azimuth: 4 views at elevation 0, FOV 49.1, radius 1.5); the real conventions
# with absolute azimuth live in the backbone plugins, which the core tests do not need
ABSOLUTE = replace(INSTANTMESH, name="test_lgm_like", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270),
                   distance=1.5, fov_y_deg=49.1, view_res=256, grid=(1, 4), input_distance=1.5,
                   input_fov_y_deg=49.1, azimuth_absolute=True, mesh_to_project=((1, 0, 0), (0, 1, 0), (0, 0, 1)))


def test_absolute_azimuth_frame_keeps_the_input_azimuth(example_object):
    with registered_conventions(ABSOLUTE):
        out = simulated_backbone({"object": str(example_object), "convention": ABSOLUTE.name, "input_elevation": 10.0,
                                  "input_azimuth": -30.0, **SMALL}, StageContext(progress=False))
    cam = out.eval_info["input_camera"]
    assert abs(camera_azimuth(cam) + 30.0) < 1e-3 and abs(camera_elevation(cam) - 10.0) < 1e-3
    assert torch.equal(out.eval_info["frame_rotation"], torch.eye(3))
    original = load_gso_object(example_object)
    assert torch.allclose(out.ground_truth.vertices, original.vertices)  # the GT frame itself
    conv = ABSOLUTE
    with torch.no_grad():
        seen = render_rgba(original, conv.input_cameras(10.0, -30.0, res=64))[0]
        front = render_rgba(original, conv.input_cameras(10.0, 0.0, res=64))[0]
    assert psnr(out.state.input_image[None, ..., :3], seen[None, ..., :3]) > 35
    assert psnr(out.state.input_image[None, ..., :3], front[None, ..., :3]) < 25
    # the MV views are the convention's absolute cameras (azimuths 0, 90, 180, 270)
    azimuths = np.array([camera_azimuth(out.state.views.cameras[i]) for i in range(4)])
    assert np.allclose((azimuths - [0, 90, 180, 270] + 180) % 360 - 180, 0, atol=1e-3)


def test_relative_azimuth_frame_still_rotates_the_input_to_zero(example_object):
    out = simulated_backbone({"object": str(example_object), "input_azimuth": -30.0, **SMALL},
                             StageContext(progress=False))
    assert abs(camera_azimuth(out.eval_info["input_camera"])) < 1e-6
    assert torch.equal(out.eval_info["frame_rotation"], rotation_about_y(30.0))


def test_the_squeeze_is_across_the_input_view_whatever_its_azimuth():
    # distorting a turned object with the input turned alike = turning the distorted object
    v = torch.randn(500, 3, dtype=torch.float64)
    turn = rotation_about_y(-30.0).double()
    plain = _distort_across_input(v, 0.3, defects.defect_rng(0, "obj", "distort"), 0.0)
    turned = _distort_across_input(v @ turn.T, 0.3, defects.defect_rng(0, "obj", "distort"), -30.0)
    assert torch.allclose(turned, plain @ turn.T, atol=1e-5)
    unturned = defects.distort_vertices(v @ turn.T, 0.3, defects.defect_rng(0, "obj", "distort"))
    assert not torch.allclose(turned, unturned, atol=1e-2)


def test_protocol_views_are_relative_to_the_input_view():
    conv = ABSOLUTE
    with registered_conventions(ABSOLUTE):
        cams = protocol_cameras(ABSOLUTE.name, 32, input_azimuth=-30.0)
    assert torch.allclose(cams.centers[0], conv.input_cameras(0.0, -30.0, res=32).centers[0], atol=1e-5)
    assert abs(camera_azimuth(cams[2]) - 60.0) < 1e-3  # the third view: 90 degrees on from the input
    default = protocol_cameras("instantmesh", 32)
    assert torch.equal(default.centers, protocol_cameras("instantmesh", 32, input_azimuth=0.0).centers)
