"""Epipolar tangency of silhouettes (camera_search.tangency) on real renders of the bundled scan:
the fundamental matrices are right for both camera kinds, the error vanishes at the true camera
and grows off it, and pairs without two tangents are left out."""
import numpy as np
import pytest
import torch

from fancy123.cameras import Cameras
from fancy123.conventions import get_convention
from fancy123.enhancers.camera_search.search import make_cameras
from fancy123.enhancers.camera_search.tangency import (TRUNCATE, TangencyScorer, fundamental_matrices, ndc_matrices,
                                                       silhouette_outline)
from fancy123.io import load_gso_object
from fancy123.render import render_rgba


@pytest.mark.parametrize("ortho", [False, True])
def test_fundamental_matrix_holds_for_projected_points(ortho):
    kw = {"ortho_extent": 1.2} if ortho else {"fov_y_deg": 30.0}
    a = Cameras.from_orbit([35.0, -5.0], [10.0, 200.0], 3.0, 256, dtype=torch.float64, **kw)
    b = Cameras.from_orbit([20.0, 20.0], [70.0, 150.0], 4.0, 320, dtype=torch.float64, **kw)
    pts = torch.rand(50, 3, dtype=torch.float64) - 0.5
    ph = torch.cat([pts, torch.ones(50, 1, dtype=torch.float64)], -1)
    Pa, Pb = ndc_matrices(a), ndc_matrices(b)
    xa, xb = ph @ Pa.transpose(1, 2), ph @ Pb.transpose(1, 2)  # (2, 50, 3) homogeneous NDC
    xa, xb = xa / xa[..., 2:], xb / xb[..., 2:]
    Fm = fundamental_matrices(Pa, Pb)
    residual = torch.einsum("npi,nij,npj->np", xb, Fm, xa)
    scale = (xb.norm(dim=-1) * (xa @ Fm.transpose(1, 2)).norm(dim=-1)).clamp_min(1e-12)
    assert float((residual.abs() / scale).max()) < 1e-9
    # and a point off the epipolar line is not on it
    assert float(torch.einsum("npi,nij,npj->np", xb + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64),
                              Fm, xa).abs().max()) > 1e-4


def test_outline_is_the_silhouette_boundary_in_ndc():
    alpha = torch.zeros(8, 8)
    alpha[2:6, 3:7] = 1.0
    pts = silhouette_outline(alpha)
    assert len(pts) == 12  # the 4 x 4 square's border pixels
    assert float(pts[:, 0].min()) == pytest.approx((2 * 3 + 1) / 8 - 1)
    assert float(pts[:, 1].max()) == pytest.approx(1 - (2 * 2 + 1) / 8)
    assert len(silhouette_outline(torch.zeros(8, 8))) == 0


@pytest.fixture(scope="module")
def lion_silhouettes(example_object):
    """The bundled scan seen by the InstantMesh input camera at elevation 25 (256 px) and by its six
    MV cameras (320 px): alpha only, as rendered."""
    conv = get_convention("instantmesh")
    mesh = load_gso_object(example_object)
    with torch.no_grad():
        inp = render_rgba(mesh, conv.input_cameras(25.0, 0.0, res=256))[0, ..., 3]
        mv = conv.mv_cameras(320)
        views = render_rgba(mesh, mv)[..., 3]
    return conv, inp, views, mv


def test_tangency_vanishes_at_the_true_camera_and_grows_off_it(lion_silhouettes):
    conv, inp, views, mv = lion_silhouettes
    scorer = TangencyScorer(inp, views, mv)
    els = np.arange(10.0, 40.5, 1.0)
    cams = make_cameras(conv, els, np.zeros_like(els), 1.0, None, 256)
    err, ok = scorer.errors(cams)
    assert err.shape == (len(els), 6, 4) and bool(ok.all())
    cost = scorer.cost(cams)
    assert abs(els[int(np.argmin(cost))] - 25.0) <= 1.0
    at_truth = float(cost[els == 25.0][0])
    assert at_truth ** 0.5 * 128 < 1.0  # RMS under a pixel of the 256 px input: outlines are pixel-quantised
    assert float(cost[els == 19.0][0]) > 10 * at_truth and float(cost[els == 31.0][0]) > 10 * at_truth
    # an azimuth error (which InstantMesh does not search) shows as well
    turned = scorer.cost(make_cameras(conv, [25.0], [6.0], 1.0, None, 256))
    assert float(turned[0]) > 10 * at_truth


def test_pairs_without_two_tangents_are_not_usable(lion_silhouettes, example_object):
    conv, inp, views, mv = lion_silhouettes
    # a view straight opposite the input sees the input camera's centre behind the object
    opposite = Cameras.from_orbit([-25.0], [180.0], conv.distance, 320, fov_y_deg=conv.fov_y_deg)
    with torch.no_grad():
        back = render_rgba(load_gso_object(example_object), opposite)[..., 3]
    scorer = TangencyScorer(inp, back, opposite)
    _, ok = scorer.errors(make_cameras(conv, [25.0], [0.0], 1.0, None, 256))
    assert not bool(ok[0, 0])
    # no usable pair is no evidence: the worst score there is
    assert scorer.cost(make_cameras(conv, [25.0], [0.0], 1.0, None, 256))[0] == pytest.approx(TRUNCATE ** 2)


def test_orthographic_cameras_have_epipoles_at_infinity_and_still_work(example_object):
    # orthographic views (CRM-like): every epipolar line is parallel, the epipole at infinity
    mesh = load_gso_object(example_object)
    ortho = dict(ortho_extent=1.1)
    views = Cameras.from_orbit([20, -10, 20, -10, 20, -10], [30, 90, 150, 210, 270, 330], 3.0, 256, **ortho)
    with torch.no_grad():
        inp = render_rgba(mesh, Cameras.from_orbit([25.0], [0.0], 3.0, 256, **ortho))[0, ..., 3]
        alpha = render_rgba(mesh, views)[..., 3]
    scorer = TangencyScorer(inp, alpha, views)
    els = np.arange(10.0, 40.5, 1.0)
    cost = scorer.cost(Cameras.from_orbit(els, np.zeros_like(els), 3.0, 256, **ortho))
    assert abs(els[int(np.argmin(cost))] - 25.0) <= 1.0
    assert float(cost[els == 19.0][0]) > 10 * float(cost[els == 25.0][0])


def test_a_view_with_an_empty_silhouette_is_left_out(lion_silhouettes):
    conv, inp, views, mv = lion_silhouettes
    broken = views.clone()
    broken[2] = 0.0  # a blank MV tile
    scorer = TangencyScorer(inp, broken, mv)
    assert scorer.usable and scorer.views_used == [0, 1, 3, 4, 5]
    els = np.arange(19.0, 31.5, 1.0)
    cost = scorer.cost(make_cameras(conv, els, np.zeros_like(els), 1.0, None, 256))
    assert abs(els[int(np.argmin(cost))] - 25.0) <= 1.0
    assert not TangencyScorer(torch.zeros_like(inp), views, mv).usable  # no input outline: no tangency


def test_mutual_cost_measures_the_views_misalignment(lion_silhouettes):
    from fancy123.enhancers.camera_search.tangency import mutual_cost

    _, _, views, mv = lion_silhouettes
    clean = mutual_cost(views, mv)
    assert clean ** 0.5 * 160 < 1.0  # under a pixel of the 320 px views at their true cameras
    # two views painted a few pixels off: the level rises with the misalignment
    moved = views.clone()
    moved[1] = torch.roll(views[1], shifts=(4, -3), dims=(0, 1))
    moved[4] = torch.roll(views[4], shifts=(-3, 4), dims=(0, 1))
    shifted = mutual_cost(moved, mv)
    assert shifted > 4 * clean and shifted ** 0.5 * 160 > 1.0
    assert np.isnan(mutual_cost(views[:1], mv[:1]))  # one view has no pair
