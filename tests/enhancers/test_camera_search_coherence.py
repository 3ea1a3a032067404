"""Silhouette coherence (camera_search.coherence) on real renders of the bundled scan in LGM's
layout (four views at elevation 0, the azimuth searched): the cost is least at the true camera
and grows off it in both angles, the views' own level measures their misalignment, and a blank
input or orthographic cameras are handled."""
import numpy as np
import pytest
import torch

from fancy123.cameras import Cameras
from fancy123.conventions import get_convention
from fancy123.enhancers.camera_search.coherence import (CoherenceScorer, mutual_cost, outside_distance,
                                                        ray_points)
from fancy123.enhancers.camera_search.search import make_cameras
from fancy123.enhancers.camera_search.tangency import TRUNCATE
from fancy123.io import load_gso_object
from fancy123.render import render_rgba


@pytest.fixture(scope="module")
def lgm_silhouettes(example_object):
    """The bundled scan at LGM's size, seen by its input camera at (20, -30) (128 px) and by its four
    MV cameras (256 px): alpha only, as rendered."""
    conv = get_convention("lgm")
    mesh = load_gso_object(example_object)
    mesh = mesh.with_(vertices=mesh.vertices * float(conv.object_radius) / float(mesh.vertices.norm(dim=-1).max()))
    mv = conv.mv_cameras(256)
    with torch.no_grad():
        inp = render_rgba(mesh, conv.input_cameras(20.0, -30.0, res=128))[0, ..., 3]
        views = render_rgba(mesh, mv)[..., 3]
    return conv, mesh, inp, views, mv


def test_outside_distance_is_zero_inside_and_grows_outside():
    alpha = torch.zeros(16, 16)
    alpha[4:8, 4:8] = 1
    d = outside_distance(alpha)
    assert float(d[5, 5]) == 0.0 and float(d[5, 10]) == pytest.approx(3 * 2 / 16)
    assert float(outside_distance(torch.zeros(8, 8)).min()) > 1  # no silhouette: far everywhere


def test_rays_cross_the_sphere_through_their_pixels():
    cams = Cameras.from_orbit([20.0], [40.0], 2.0, 64, fov_y_deg=40.0)
    ndc = torch.tensor([[0.0, 0.0], [0.3, -0.2], [0.99, 0.99]])
    pts, meets = ray_points(cams.full_matrix, ndc, 0.5, 9)
    assert pts.shape == (1, 3, 9, 4) and meets.tolist() == [[True, True, False]]
    clip = pts[0, :2] @ cams.full_matrix[0].T
    assert torch.allclose(clip[..., :2] / clip[..., 3:], ndc[:2, None].expand(-1, 9, -1), atol=1e-4)
    assert torch.allclose(pts[0, 0, [0, -1], :3].norm(dim=-1), torch.tensor([0.5, 0.5]), atol=1e-4)


def test_coherence_is_least_at_the_true_camera(lgm_silhouettes):
    conv, mesh, inp, views, mv = lgm_silhouettes
    scorer = CoherenceScorer(inp, views, mv, radius=1.3 * float(mesh.vertices.norm(dim=-1).max()))
    els, azs = np.meshgrid(np.arange(14.0, 26.5, 2.0), np.arange(-36.0, -23.5, 2.0), indexing="ij")
    cost = scorer.cost(make_cameras(conv, els.ravel(), azs.ravel(), 1.0, None, 128))
    i = int(np.argmin(cost))
    assert abs(els.ravel()[i] - 20) <= 2 and abs(azs.ravel()[i] + 30) <= 2
    at_truth = float(scorer.cost(make_cameras(conv, [20.0], [-30.0], 1.0, None, 128))[0])
    assert at_truth ** 0.5 * 64 < 1.0  # under a pixel RMS of the 128 px input
    off = scorer.cost(make_cameras(conv, [14.0, 26.0, 20.0, 20.0], [-30.0, -30.0, -36.0, -24.0], 1.0, None, 128))
    assert bool((off > 4 * at_truth).all()), (off, at_truth)


def test_mutual_cost_measures_the_views_misalignment(lgm_silhouettes):
    _, mesh, _, views, mv = lgm_silhouettes
    radius = 1.3 * float(mesh.vertices.norm(dim=-1).max())
    clean = mutual_cost(views, mv, radius)
    moved = views.clone()
    moved[1] = torch.roll(views[1], shifts=(4, -3), dims=(0, 1))
    moved[3] = torch.roll(views[3], shifts=(-3, 4), dims=(0, 1))
    assert clean ** 0.5 * 128 < 1.0 and mutual_cost(moved, mv, radius) > 4 * clean
    assert np.isnan(mutual_cost(views[:1], mv[:1], radius))


def test_blank_input_scores_the_cap_and_orthographic_cameras_work(example_object, lgm_silhouettes):
    conv, mesh, inp, views, mv = lgm_silhouettes
    blank = CoherenceScorer(torch.zeros_like(inp), views, mv, radius=1.0)
    assert not blank.usable
    assert blank.cost(make_cameras(conv, [20.0], [-30.0], 1.0, None, 128))[0] == pytest.approx(TRUNCATE ** 2)
    # orthographic views (CRM-like): parallel rays
    ortho = dict(ortho_extent=0.7)
    cams = Cameras.from_orbit([0, 0, 0, 0], [0, 90, 180, 270], 3.0, 256, **ortho)
    with torch.no_grad():
        alpha = render_rgba(mesh, cams)[..., 3]
        o_inp = render_rgba(mesh, Cameras.from_orbit([20.0], [-30.0], 3.0, 128, **ortho))[0, ..., 3]
    scorer = CoherenceScorer(o_inp, alpha, cams, radius=0.7)
    els = np.arange(10.0, 30.5, 2.0)
    cost = scorer.cost(Cameras.from_orbit(els, np.full_like(els, -30.0), 3.0, 128, **ortho))
    assert abs(els[int(np.argmin(cost))] - 20.0) <= 2.0
