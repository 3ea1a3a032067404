"""normal_err on real renders: 0 for the ground truth, the tilt of a tilted plane, positive
(and growing) for a smoothed scan whose Chamfer distance barely moves."""
import math

import pytest
import torch

from fancy123.eval.protocol import protocol_cameras, render_normal_views
from fancy123.io import load_gso_object
from fancy123.metrics.geometry import chamfer_distance
from fancy123.metrics.normals import normal_angles, normal_error
from fancy123.state import Mesh

CAMS = protocol_cameras("instantmesh", 64)  # the 24 protocol views


def _square(tilt_deg: float = 0.0) -> Mesh:
    """A flat 1.2-wide square through the origin, facing +Z, turned about the vertical axis."""
    a = math.radians(tilt_deg)
    corners = torch.tensor([[-0.6, -0.6, 0.0], [0.6, -0.6, 0.0], [0.6, 0.6, 0.0], [-0.6, 0.6, 0.0]])
    rot = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1.0, 0], [-math.sin(a), 0, math.cos(a)]])
    return Mesh(corners @ rot.T, torch.tensor([[0, 1, 2], [0, 2, 3]]))


def _smoothed(mesh: Mesh, iterations: int, step: float = 0.5) -> Mesh:
    """Umbrella (neighbour-average) smoothing of the vertices: removes fine relief."""
    v, f = mesh.vertices.clone(), mesh.faces
    src = torch.cat([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    dst = torch.cat([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    count = torch.zeros(len(v)).index_add_(0, dst, torch.ones(len(dst)))[:, None].clamp_min(1)
    for _ in range(iterations):
        mean = torch.zeros_like(v).index_add_(0, dst, v[src]) / count
        v = v + step * (mean - v)
    return mesh.with_(vertices=v)


def test_ground_truth_against_itself_is_zero(example_object):
    gt = load_gso_object(example_object)
    normals = render_normal_views(gt, CAMS)
    assert normal_error(normals, normals) == 0.0


@pytest.mark.parametrize("tilt", [5.0, 20.0])
def test_a_tilted_plane_is_off_by_its_tilt(tilt):
    flat, tilted = render_normal_views(_square(), CAMS), render_normal_views(_square(tilt), CAMS)
    _, both = normal_angles(tilted, flat)
    assert int(both.sum()) > 1000  # the views see the square from front and back
    assert normal_error(tilted, flat) == pytest.approx(tilt, abs=1e-4)


def test_only_pixels_both_cover_count():
    flat = render_normal_views(_square(), CAMS)
    shifted = _square()
    shifted = shifted.with_(vertices=shifted.vertices + torch.tensor([0.6, 0.0, 0.0]))  # half overlaps
    assert normal_error(render_normal_views(shifted, CAMS), flat) == pytest.approx(0.0, abs=1e-6)
    away = _square().with_(vertices=_square().vertices + torch.tensor([5.0, 0.0, 0.0]))
    assert math.isnan(normal_error(render_normal_views(away, CAMS), flat))


def test_smoothing_away_relief_raises_the_normal_error_not_the_chamfer_distance(example_object):
    gt = load_gso_object(example_object)
    target = render_normal_views(gt, CAMS)
    light, heavy = _smoothed(gt, 3), _smoothed(gt, 15)
    err_light = normal_error(render_normal_views(light, CAMS), target)
    err_heavy = normal_error(render_normal_views(heavy, CAMS), target)
    assert 0.5 < err_light < err_heavy
    cd = chamfer_distance(heavy, gt, n=20_000)
    assert cd < 2e-3, cd  # measured 0.001 (the simulated backbone's distortion: 0.002): Chamfer misses it


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="normal_err wants two"):
        normal_error(torch.zeros(2, 8, 8, 3), torch.zeros(2, 8, 9, 3))
