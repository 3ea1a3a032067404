import math

import pytest
import torch

from fancy123.cameras import Cameras
from fancy123.conventions import convention_names, get_convention
from fancy123.state import InputError


def test_orbit_positions_follow_the_spec_frame():
    cams = Cameras.from_orbit([0, 0, 90, 30], [0, 90, 0, 45], 2.0, 64, fov_y_deg=30)
    e, a = math.radians(30), math.radians(45)
    want = torch.tensor([[0, 0, 2.0], [2.0, 0, 0], [0, 2.0, 0],
                         [2 * math.cos(e) * math.sin(a), 2 * math.sin(e), 2 * math.cos(e) * math.cos(a)]])
    assert torch.allclose(cams.centers, want, atol=1e-5)


def test_look_at_origin_projects_to_centre_and_up_is_up():
    cams = Cameras.from_orbit([20, -10], [30, 270], 4.0, (60, 80), fov_y_deg=30)
    px, depth = cams.project(torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]]))
    assert torch.allclose(px[:, 0], torch.tensor([40.0, 30.0]).expand(2, 2), atol=1e-4)
    assert torch.allclose(depth[:, 0], torch.tensor([4.0, 4.0]), atol=1e-5)
    assert (px[:, 1, 1] < px[:, 0, 1]).all()  # +Y appears above the centre (row 0 = top)


def test_right_is_plus_x_from_the_front_and_intrinsics():
    cam = Cameras.from_orbit([0], [0], 3.0, 100, fov_y_deg=40)
    px, _ = cam.project(torch.tensor([[0.3, 0.0, 0.0]]))
    assert px[0, 0, 0] > 50  # from +Z with up +Y, +X is to the right
    k = cam.intrinsics()[0]
    f = 50 / math.tan(math.radians(20))
    assert torch.allclose(k, torch.tensor([[f, 0, 50], [0, f, 50], [0, 0, 1]]), atol=1e-3)
    assert torch.isclose(px[0, 0, 0], torch.tensor(50 + f * 0.3 / 3.0), atol=1e-3)


def test_orthographic_ignores_depth_and_top_view_is_valid():
    cam = Cameras.from_orbit([0, 90, -90], [0, 0, 0], 2.0, 64, ortho_extent=1.0)
    pts = torch.tensor([[0.5, 0.0, 0.9], [0.5, 0.0, -0.9]])
    px, _ = cam[0].project(pts)
    assert torch.allclose(px[0, 0], px[0, 1], atol=1e-5) and torch.isclose(px[0, 0, 0], torch.tensor(48.0))
    assert torch.isfinite(cam.world_to_cam).all()
    dirs = cam.view_directions(torch.zeros(1, 3))
    assert torch.allclose(dirs[:, 0], torch.tensor([[0, 0, 1.0], [0, 1.0, 0], [0, -1.0, 0]]), atol=1e-5)


def test_look_at_is_differentiable_wrt_eye():
    eye = torch.tensor([[0.5, 0.3, 3.0]], requires_grad=True)
    cam = Cameras.from_eye(eye, 32, fov_y_deg=30)
    px, _ = cam.project(torch.tensor([[0.2, 0.1, 0.0]]))
    px.sum().backward()
    assert torch.isfinite(eye.grad).all() and eye.grad.abs().sum() > 0


@pytest.mark.parametrize("name", convention_names())
def test_conventions_build_cameras(name):
    conv = get_convention(name)
    cams = conv.mv_cameras()
    assert len(cams) == conv.num_views and cams.resolution == (conv.view_res, conv.view_res)
    assert torch.isfinite(cams.full_matrix).all()
    assert abs(abs(torch.linalg.det(torch.tensor(conv.mesh_matrix()))) - 1) < 1e-9


def test_unknown_convention():
    with pytest.raises(InputError, match="known: .*instantmesh"):
        get_convention("nope")
