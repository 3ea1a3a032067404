"""Camera search on a real scan (the bundled lion, simulated backbone): it recovers a known input
elevation, refuses an input it cannot match, and says when it is unsure."""
import logging
from dataclasses import replace

import numpy as np
import pytest
import torch

from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import INSTANTMESH, get_convention
from fancy123.enhancers.camera_search import CameraSearchConfig, camera_search_enhancer, search_camera
from fancy123.state import InputError, State
from fancy123.testing import registered_conventions

# MV tiles at the convention's 320 px: the search fits the mesh to their silhouettes, whose
# misalignment (pixels of a tile) would be five times larger, relatively, on 64 px tiles
LOW = {"remesh_faces": 12000, "input_res": 256, "distort": 0.0, "blur": 0.0}


def _sim(example_object, **over):
    cfg = SimulatedBackboneConfig(object=str(example_object), **{**LOW, **over})
    return simulated_backbone(cfg, StageContext(progress=False))


def _true_elevation(result) -> float:
    eye = result.eval_info["input_camera"].centers[0]
    return float(torch.rad2deg(torch.asin(eye[1] / eye.norm())))


def _copy(s: State) -> State:
    return State(input_image=s.input_image, mesh=s.mesh.clone(), convention=s.convention, views=s.views)


@pytest.fixture(scope="module")
def elevated(example_object):
    return _sim(example_object, input_elevation=20.0)


@pytest.mark.parametrize("metric,mv_fit_steps", [("mse", 60), ("lpips_alex", 0)])
def test_recovers_known_elevation(elevated, metric, mv_fit_steps, weights_dir):
    state = _copy(elevated.state)
    assert state.input_camera is None  # the backbone does not tell
    cfg = CameraSearchConfig(metric=metric, mv_fit_steps=mv_fit_steps)
    out = camera_search_enhancer(state, cfg, StageContext(progress=False))
    found = out.artifacts["input_elevation_found"]
    assert abs(found - _true_elevation(elevated)) <= 2.0, found
    assert abs(_true_elevation(elevated) - 20.0) < 1e-3
    assert out.artifacts["input_azimuth_found"] == 0.0  # InstantMesh: relative azimuth, not searched
    assert out.input_camera is not None and out.input_camera.resolution == (256, 256)
    assert out.artifacts["input_camera_iou"] > 0.9
    assert 0 < out.artifacts["input_camera_confidence"] <= 1


# A convention with absolute azimuths (LGM-like: 4 views at elevation 0, FOV 49.1, radius 1.5);
# the real ones live in the backbone plugins, which the core tests do not need.
ABSOLUTE = replace(INSTANTMESH, name="test_absolute_azimuth", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270),
                   distance=1.5, fov_y_deg=49.1, view_res=256, grid=(1, 4), input_distance=1.5,
                   input_fov_y_deg=49.1, azimuth_absolute=True, mesh_to_project=((1, 0, 0), (0, 1, 0), (0, 0, 1)))


def test_absolute_azimuth_convention_searches_both_angles(example_object):
    with registered_conventions(ABSOLUTE):
        res = _sim(example_object, convention=ABSOLUTE.name, input_elevation=10.0, input_res=128)
        cfg = CameraSearchConfig(metric="mse", res=64, elevation_step=10, azimuth_step=10, fine_step=2, fine_span=4)
        est = search_camera(res.state.mesh, res.state.input_image, ABSOLUTE, cfg)
    assert est.evaluated > 19 * 36  # the coarse grid covers both angles
    assert abs(est.elevation - _true_elevation(res)) <= 3.0
    assert abs(est.azimuth - (-30.0)) <= 3.0  # absolute azimuth: the backbone keeps input_azimuth (-30)


@pytest.fixture(scope="module")
def distorted(example_object):
    """The lion at the backbone's realistic shape defects (squeeze + bulge 0.3, flattening 0.1)."""
    return _sim(example_object, input_elevation=40.0, distort=0.3, blur=0.02)


def test_mv_fit_undoes_shape_error_for_the_search(distorted, weights_dir):
    from fancy123.enhancers.camera_search.mv_fit import fit_to_views

    state = distorted.state
    fit = fit_to_views(state.mesh, state.views, 60, 0.01, 96, 1e5)
    assert fit.loss_best < 0.6 * fit.loss_start  # the MV silhouettes explained much better
    assert fit.mesh.faces is state.mesh.faces and torch.equal(fit.mesh.vertex_colors, state.mesh.vertex_colors)
    true_cam = distorted.eval_info["input_camera"]
    scorer_cfg = CameraSearchConfig(metric="mse")
    from fancy123.enhancers.camera_search.search import ViewScorer

    ious = []
    for mesh in (state.mesh, fit.mesh):  # the input view was no part of the fit, yet its outline improves
        scorer = ViewScorer(mesh, state.input_image, get_convention("instantmesh"), scorer_cfg)
        ious.append(float(scorer.iou(scorer.render(true_cam.with_resolution(scorer.res)))[0]))
    assert ious[1] > ious[0] + 0.05, ious

    # the search on the fitted copy finds the elevation; the state's mesh is left as it was
    s = _copy(state)
    before = s.mesh.vertices.clone()
    with_fit = camera_search_enhancer(s, CameraSearchConfig(), StageContext(progress=False))  # the defaults
    assert torch.equal(with_fit.mesh.vertices, before)
    assert with_fit.artifacts["camera_estimate"].mv_fit is not None
    assert abs(with_fit.artifacts["input_elevation_found"] - 40.0) <= 2.0


def test_empty_or_disjoint_silhouette_is_a_clear_error(elevated):
    state = elevated.state
    conv = get_convention(state.convention)
    empty = state.input_image.clone()
    empty[..., 3] = 0
    with pytest.raises(InputError, match="alpha is empty"):
        search_camera(state.mesh, empty, conv, CameraSearchConfig(metric="mse"))
    corner = torch.zeros_like(state.input_image)
    corner[:6, :6] = 1.0  # an object no render of the centred mesh reaches
    with pytest.raises(InputError, match="overlaps no render"):
        search_camera(state.mesh, corner, conv, CameraSearchConfig(metric="mse"))


def test_symmetric_object_is_reported_ambiguous(caplog):
    # an ellipsoid coloured by sign(x z) looks the same from azimuth 0 and 180 (a half turn about
    # the vertical axis maps it onto itself) and different from 90 and 270
    import trimesh

    from fancy123.render import render_rgba
    from fancy123.state import Mesh

    tm = trimesh.creation.icosphere(subdivisions=3)
    v = torch.tensor(tm.vertices, dtype=torch.float32) * torch.tensor([0.9, 0.6, 0.5])
    side = torch.sign(v[:, 0] * v[:, 2])[:, None]
    colors = (0.5 + 0.4 * side * torch.tensor([[1.0, -1.0, 0.5]])).clamp(0, 1)
    mesh = Mesh(v, torch.tensor(tm.faces, dtype=torch.int64), colors)
    conv = get_convention("instantmesh")
    with torch.no_grad():
        image = render_rgba(mesh, conv.input_cameras(30.0, 0.0, res=128))[0]
    s = State(input_image=image, mesh=mesh, convention="instantmesh")
    cfg = CameraSearchConfig(mode="elevation_azimuth", metric="mse", res=64, fine_span=0)
    with caplog.at_level(logging.WARNING, logger="fancy123.enhancers.camera_search.enhancer"):
        out = camera_search_enhancer(s, cfg, StageContext(progress=False))
    est = out.artifacts["camera_estimate"]
    assert abs(est.elevation - 30.0) <= 1.0 and min(abs(est.azimuth), abs(abs(est.azimuth) - 180)) <= 1.0
    el2, az2, _ = est.runner_up
    assert abs(el2 - 30.0) <= 1.0 and abs(abs(az2 - est.azimuth) - 180) <= 1.0  # the half-turned camera
    assert est.confidence < 0.1
    assert "ambiguous: best basin elevation" in caplog.text and "vs elevation" in caplog.text


def test_auto_metric_is_lpips_with_its_weights_and_mse_without(tmp_path, monkeypatch, caplog):
    """``metric=auto`` (the default) lets the stage run on a machine without network weights."""
    from fancy123.enhancers.camera_search.search import search_metric

    assert search_metric("mse") == "mse" and search_metric("lpips_vgg") == "lpips_vgg"
    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(tmp_path))  # an empty folder: no LPIPS weights
    with caplog.at_level("WARNING"):
        assert search_metric("auto") == "mse"
    assert "lpips_alex.pth" in caplog.text and "metric=mse" in caplog.text
    (tmp_path / "lpips_alex.pth").write_bytes(b"")  # only its presence is checked here
    assert search_metric("auto") == "lpips_alex"
    assert search_metric("auto", fitted=True) == "mse"  # a mesh fitted to the MV silhouettes


def test_mv_colors_paint_the_search_copy_with_the_views(distorted):
    """The MV images unprojected onto the fitted copy are closer to the input picture at the true
    camera than the backbone's blurred vertex colours; the shape is the fit's either way."""
    from fancy123.enhancers.camera_search.search import ViewScorer, search_proxy

    state = distorted.state
    conv = get_convention("instantmesh")
    plain = search_proxy(state.mesh, state.views, CameraSearchConfig(mv_fit_steps=20, mv_colors=False))
    painted = search_proxy(state.mesh, state.views, CameraSearchConfig(mv_fit_steps=20, mv_colors=True))
    assert torch.equal(plain.mesh.vertices, painted.mesh.vertices)
    assert not torch.equal(plain.mesh.vertex_colors, painted.mesh.vertex_colors)
    assert torch.equal(state.mesh.vertex_colors, distorted.state.mesh.vertex_colors)  # the state's mesh untouched
    errors = []
    for proxy in (plain, painted):
        scorer = ViewScorer(proxy.mesh, state.input_image, conv, CameraSearchConfig(metric="mse", res=128))
        r = scorer.render(distorted.eval_info["input_camera"].with_resolution(scorer.res))
        both = (r[..., 3] > 0.5) & (scorer.target_alpha > 0.5)
        errors.append(float((r[..., :3] - scorer.target_rgb).square().sum(-1)[both].mean()))
    assert errors[1] < 0.9 * errors[0], errors


def test_filled_alpha_fills_holes_and_keeps_the_outline_coverage():
    """An antialiased ring: its enclosed hole becomes opaque, the outer edge keeps its partial
    coverage (rounding it up would widen the silhouette, and the MV fit would inflate the mesh)."""
    from fancy123.enhancers.camera_search.mv_fit import filled_alpha

    n = 256
    yy, xx = torch.meshgrid(torch.arange(n) + 0.5, torch.arange(n) + 0.5, indexing="ij")
    r = ((xx - n / 2) ** 2 + (yy - n / 2) ** 2).sqrt()
    ring = ((r < 90.3) & (r > 30.0)).float()[None]  # a hole of radius 30 inside a disc of 90.3
    disc = (r < 90.3).float()[None]
    out = filled_alpha(ring, 64)
    expected = torch.nn.functional.interpolate(disc[:, None], size=(64, 64), mode="area")[:, 0]
    torch.testing.assert_close(out, expected, atol=1e-6, rtol=0)  # the hole filled, the edge as it was
    assert ((out > 0) & (out < 1)).any()  # the edge is still partial


def test_mv_fit_calibration_leaves_a_mesh_that_explains_its_views(elevated):
    """Views rendered from the mesh itself: the fit should leave the mesh where it is. The
    clustered stand-in's outline is smaller than the mesh's, so without the calibration the fit
    inflates the mesh; with it the mesh stays within a fraction of that."""
    from fancy123.enhancers.camera_search.mv_fit import fit_to_views
    from fancy123.render import render_rgba
    from fancy123.state import Views

    mesh, cams = elevated.state.mesh, elevated.state.views.cameras
    own = Views(render_rgba(mesh, cams), cams)
    radius = mesh.vertices.norm(dim=-1)
    growth = {}
    for steps in (0, 20):
        fit = fit_to_views(mesh, own, 30, 0.01, 96, 2e4, proxy_faces=2000, calibration_steps=steps)
        growth[steps] = float((fit.mesh.vertices.norm(dim=-1) - radius).mean() / radius.mean())
    assert growth[0] > 0.003, growth  # the stand-in's shrinkage, made up by inflating the mesh
    assert abs(growth[20]) < 0.4 * growth[0], growth


def test_epipolar_tangency_undoes_the_bias_of_a_wrong_shape(distorted):
    # the squeezed, bulged and flattened lion searched as it is (no MV fit): the render distance
    # alone trades its shape error against the camera; the silhouettes' epipolar tangency with
    # the MV views knows no mesh
    state = distorted.state
    conv = get_convention(state.convention)
    found = {}
    for w in (0.0, 1.0):
        cfg = CameraSearchConfig(metric="mse", mv_fit_steps=0, mv_colors=False, epipolar_weight=w)
        est = search_camera(state.mesh, state.input_image, conv, cfg, views=state.views)
        found[w] = est.elevation
        assert (est.outline_px is None) == (w == 0.0)
    assert abs(found[1.0] - 40.0) <= 2.0, found
    assert abs(found[0.0] - 40.0) > abs(found[1.0] - 40.0), found


def test_absolute_azimuth_search_scores_the_views_coherence(example_object):
    """With MV views in an absolute-azimuth layout, ``outline_term=auto`` is the silhouette
    coherence, floored by the views' own level, and the search finds both angles of the
    distorted lion; in elevation and full mode it is the tangency."""
    with registered_conventions(ABSOLUTE):
        res = _sim(example_object, convention=ABSOLUTE.name, input_elevation=20.0, distort=0.3)
        cfg = CameraSearchConfig(mv_fit_res=96)
        est = search_camera(res.state.mesh, res.state.input_image, ABSOLUTE, cfg, views=res.state.views)
    assert est.outline_term == "coherence" and est.outline_px is not None and est.outline_px < 10
    assert abs(est.elevation - _true_elevation(res)) <= 3.0 and abs(est.azimuth - (-30.0)) <= 3.0
    assert sum(est.term_weights) == pytest.approx(2.0) and est.term_weights != (1.0, 1.0)  # weighted here
    elev = search_camera(res.state.mesh, res.state.input_image, ABSOLUTE,
                         CameraSearchConfig(mode="elevation", mv_fit_steps=0, mv_colors=False), views=res.state.views)
    assert elev.outline_term == "tangency" and elev.term_weights == (1.0, 1.0)  # fixed in elevation mode
    full = search_camera(res.state.mesh, res.state.input_image, ABSOLUTE,
                         CameraSearchConfig(mode="full", fov_steps=1, azimuth_step=45, elevation_step=30, mv_fit_steps=0,
                                            mv_colors=False), views=res.state.views)
    assert full.outline_term == "tangency"


def test_render_floor_leaves_small_render_differences_to_the_outline():
    """A copy that matches the input nowhere better than 0.41 (a flat spatula's, say) tells two
    cameras 0.44 and 0.51 apart less than its ratio says: with the floor the outline term, which
    prefers the second camera, decides; without it the render distance does."""
    from fancy123.enhancers.camera_search.search import CandidateScores

    loss, outline = np.array([0.44, 0.51]), np.array([2.4e-4, 2.1e-4])
    scores = CandidateScores(None, object(), weight=1.0, floor=1e-4)
    assert np.argmin(scores.combine(loss, outline)) == 0
    scores.render_floor = 1.0 * 0.41
    assert np.argmin(scores.combine(loss, outline)) == 1
    assert np.allclose(scores.combine(loss, None), np.log(loss + 0.41))  # no outline term: the floored distance


def test_render_floor_defaults_to_the_mode_it_was_measured_in():
    from fancy123.enhancers.camera_search.search import render_floor, search_mode

    auto = CameraSearchConfig()
    assert search_mode(auto, INSTANTMESH) == "elevation" and render_floor(auto, "elevation") == 0.0
    assert search_mode(auto, ABSOLUTE) == "elevation_azimuth" and render_floor(auto, "elevation_azimuth") == 1.0
    assert render_floor(auto, "full") == 0.0
    assert render_floor(CameraSearchConfig(render_floor=0.5), "elevation") == 0.5


def test_term_weights_favour_the_term_that_alone_tells_its_basins_apart():
    """A term whose coarse grid has one clear basin weighs more than one with two alike basins; the
    weights sum to 2, and k = 0 or equal confidences leave the fixed (1, 1)."""
    from fancy123.enhancers.camera_search.search import _best_basin, term_weights

    ee, aa = np.meshgrid(np.array([-10.0, 0.0, 10.0]), np.arange(0.0, 360.0, 45.0), indexing="ij")
    two_alike = np.zeros(ee.shape)
    two_alike[1, 2], two_alike[1, 6] = -1.0, -0.98  # e.g. a round object's outline: two turns alike
    one_clear = np.zeros(ee.shape)
    one_clear[1, 6] = -1.0  # its second basin is the flat rest: confidence 1 - exp(-1)
    c = _best_basin(one_clear, ee, aa, True)[4]
    assert c == pytest.approx(1 - np.exp(-1.0)) and _best_basin(two_alike, ee, aa, True)[4] < 0.03
    w_render, w_outline = term_weights(two_alike, one_clear, ee, aa, True, k=1.0)
    assert w_render + w_outline == pytest.approx(2.0) and w_outline > 1.2 > 1 > 0.8 > w_render
    assert term_weights(two_alike, one_clear, ee, aa, True, k=0.0) == (1.0, 1.0)
    assert term_weights(one_clear, one_clear, ee, aa, True, k=1.0) == pytest.approx((1.0, 1.0))
    # elevation-only grids (one azimuth column) work the same way
    col = np.array([[0.0], [-1.0], [0.0]])
    assert term_weights(col, col, ee[:, :1], aa[:, :1], False, k=1.0) == pytest.approx((1.0, 1.0))


def test_term_weights_let_a_confident_outline_outvote_an_unsure_render():
    """The flat spatula's numbers at the true and a camera 10 degrees off: the floored render
    distance prefers the wrong camera by a little; with the weights of its coarse grid (the
    render's basins alike, the outline's clear) the outline term, which prefers the truth, decides."""
    from fancy123.enhancers.camera_search.search import CandidateScores

    loss, outline = np.array([0.44, 0.51]), np.array([2.3e-4, 2.1e-4])
    scores = CandidateScores(None, object(), weight=1.0, floor=9.7e-5)
    scores.render_floor = 0.41
    assert np.argmin(scores.combine(loss, outline)) == 0
    scores.term_weights = (0.794, 1.206)
    assert np.argmin(scores.combine(loss, outline)) == 1
    assert np.allclose(scores.combine(loss, None), 0.794 * np.log(loss + 0.41))  # no outline: one term, same argmin


def test_term_confidence_defaults_to_the_mode_it_was_measured_in():
    from fancy123.enhancers.camera_search.search import term_confidence

    auto = CameraSearchConfig()
    assert term_confidence(auto, "elevation_azimuth") == 1.0
    assert term_confidence(auto, "elevation") == 0.0 and term_confidence(auto, "full") == 0.0
    assert term_confidence(CameraSearchConfig(term_confidence=0.5), "elevation") == 0.5
