"""The ``appearance`` enhancer on a real scanned object (simulated backbone), against direct
unprojection and against the true misalignment the backbone keeps for evaluation. Most tests run
at low resolution with the smooth warp alone (``LOW``); one runs at the backbone's realistic
defaults."""
from dataclasses import replace

import pytest
import torch
from omegaconf import OmegaConf

from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.config import ConfigError, documented
from fancy123.conventions import INSTANTMESH
from fancy123.enhancers.appearance import AppearanceConfig, appearance_enhancer, dense_field, grid_size, warp
from fancy123.enhancers.appearance.enhancer import enhance_appearance
from fancy123.enhancers.appearance.samples import Samples
from fancy123.enhancers.unproject import unproject_enhancer
from fancy123.state import InputError, State
from fancy123.testing import registered_conventions

LOW = {"view_res": 128, "remesh_faces": 12000, "input_res": 64, "distort": 0.0, "blur": 0.0, "flatten": 0.0,
       "geometry_smooth": 0.0, "mv_warp_fine_px": 0.0, "mv_color_jitter": 0.0, "mv_detail_noise": 0.0,
       "normal_residual_px": 0.0, "normal_noise_deg": 0.0}  # the smooth warp alone, as these tests were written
FAST = AppearanceConfig(opt_res=96)


def _sim(example_object, **over):
    cfg = SimulatedBackboneConfig(object=str(example_object), **{**LOW, **over})
    return simulated_backbone(cfg, StageContext(progress=False)).state


def _copy(s: State) -> State:
    return State(input_image=s.input_image, mesh=s.mesh.clone(), convention=s.convention, views=s.views)


@pytest.fixture(scope="module")
def warped_state(example_object):
    return _sim(example_object, mv_warp_px=2.0)


def test_residual_warp_after_appearance_is_well_below_the_initial_warp(example_object):
    """With every view defect at the backbone's realistic defaults (two-scale misalignment,
    photometric jitter, detail noise, misaligned and noisy normal maps) on exact geometry, the
    fields undo much of the true per-view warp. View k's warped pixel p shows the clean render
    at ``d(p) + w(p + d(p))``, the residual. (On a distorted or flattened mesh the fields
    rightly follow the mesh instead, so the truth's warp is no yardstick there.) Measured on
    the lion at 20k faces: 2.97 px RMS before, 2.09 after; the 1 px fine warp is finer than
    the 20 x 20 grid can follow."""
    from fancy123.backbones.view_defects import compose_warps

    cfg = SimulatedBackboneConfig(object=str(example_object), remesh_faces=20000, input_res=128,
                                  distort=0.0, flatten=0.0, geometry_smooth=0.0)
    out = simulated_backbone(cfg, StageContext(progress=False))
    truth = out.eval_info["mv_warp_fields"]                                  # (N, H, W, 2) px
    _, result, _ = enhance_appearance(out.state.mesh, out.state.views, AppearanceConfig())
    residual = compose_warps(truth, dense_field(result.fields, tuple(truth.shape[1:3])).to(truth))
    fg = out.eval_info["mv_clean_images"][..., 3] > 0.5

    def rms(f):
        return float(f[fg].norm(dim=-1).square().mean().sqrt())

    before, after = rms(truth), rms(residual)
    assert before > 2.5, before   # 3 px smooth + 1 px fine
    assert after < 0.8 * before, (after, before)
    # the fields are no mere shrinking of the truth: removing them brings back the full warp
    assert rms(compose_warps(truth, -dense_field(result.fields, tuple(truth.shape[1:3])).to(truth))) > before


def test_appearance_makes_views_agree(warped_state, tmp_path):
    ctx = StageContext(progress=False, out_dir=tmp_path, stage_index=1)
    ghost = unproject_enhancer(_copy(warped_state), None, ctx).artifacts["mv_disagreement"]
    out = appearance_enhancer(_copy(warped_state), FAST, ctx)
    fixed = out.artifacts["mv_disagreement"]
    assert fixed < 0.75 * ghost, (fixed, ghost)
    colors = out.mesh.vertex_colors
    assert colors.shape == (out.mesh.num_vertices, 3) and torch.isfinite(colors).all()
    assert float(colors.min()) >= 0 and float(colors.max()) <= 1
    assert (tmp_path / "stages" / "01_appearance_views.png").is_file()


def test_zero_warp_matches_direct_unprojection(example_object):
    state = _sim(example_object, mv_warp_px=0.0)
    ctx = StageContext(progress=False)
    direct = unproject_enhancer(_copy(state), None, ctx)
    out = appearance_enhancer(_copy(state), {"opt_res": 96}, ctx)
    diff = (out.mesh.vertex_colors - direct.mesh.vertex_colors).abs()
    # the fields drift a little even then (the re-render of vertex colours is blurrier than the
    # images; a fraction of a pixel), far below the 2 px warps this stage undoes
    assert float(diff.mean()) < 0.02, float(diff.mean())
    assert out.artifacts["appearance_field_rms_px"] < 0.6
    assert abs(out.artifacts["mv_disagreement"] - direct.artifacts["mv_disagreement"]) < 5e-3


def test_unseen_vertices_keep_the_backbone_colours_whatever_ran_before(warped_state):
    ctx = StageContext(progress=False)
    cfg = AppearanceConfig(opt_res=96, iterations=5)
    alone = appearance_enhancer(_copy(warped_state), cfg, ctx)
    after = _copy(warped_state)
    # a stage before that repaints every vertex (here: propagated unprojection)
    after = unproject_enhancer(after, {"keep_unseen": False}, ctx)
    assert not torch.equal(after.mesh.vertex_colors, warped_state.mesh.vertex_colors)
    after = appearance_enhancer(after, cfg, ctx)
    assert torch.equal(alone.mesh.vertex_colors, after.mesh.vertex_colors)
    # and unproject itself, after a stage that changed the colours
    again = unproject_enhancer(_copy(warped_state), None, ctx)
    twice = unproject_enhancer(unproject_enhancer(_copy(warped_state), {"keep_unseen": False}, ctx), None, ctx)
    assert torch.equal(again.mesh.vertex_colors, twice.mesh.vertex_colors)


def test_zero_iterations_is_direct_unprojection(warped_state):
    ctx = StageContext(progress=False)
    direct = unproject_enhancer(_copy(warped_state), None, ctx)
    # the same foreground threshold as the unproject enhancer (245/255; the config rounds it to 0.96)
    cfg = OmegaConf.create({"iterations": 0, "alpha_threshold": 245 / 255, "w_prior": 0.0})
    out = appearance_enhancer(_copy(warped_state), cfg, ctx)
    torch.testing.assert_close(out.mesh.vertex_colors, direct.mesh.vertex_colors, atol=1e-5, rtol=0)


def test_prior_is_one_more_observation_of_each_seen_vertex(warped_state):
    """``w_prior``: where views colour a vertex, the backbone's colour joins their weighted mean
    with weight ``w_prior``; unseen vertices keep it whatever the weight."""
    from fancy123.enhancers.appearance.samples import plan_settings
    from fancy123.unprojection import UnprojectionPlan

    ctx = StageContext(progress=False)
    base = warped_state.mesh.vertex_colors
    cfg = {"iterations": 0, "alpha_threshold": 245 / 255}
    views_only = appearance_enhancer(_copy(warped_state), {**cfg, "w_prior": 0.0}, ctx).mesh.vertex_colors
    prior = appearance_enhancer(_copy(warped_state), {**cfg, "w_prior": 0.5}, ctx).mesh.vertex_colors
    plan = UnprojectionPlan.build(warped_state.mesh, warped_state.views.cameras,
                                  **{**plan_settings(AppearanceConfig(alpha_threshold=245 / 255), 3), "mode": "overwrite"})
    wsum = plan.view_weights(warped_state.views.images).sum(0)
    seen = wsum > 0
    assert 0.2 < float(seen.float().mean()) < 1.0  # both kinds of vertex occur
    expect = (wsum[:, None] * views_only + 0.5 * base) / (wsum + 0.5)[:, None]
    torch.testing.assert_close(prior[seen], expect[seen], atol=1e-5, rtol=0)
    torch.testing.assert_close(prior[~seen], base[~seen])
    # the prior pulls the views' colours toward the backbone's, more where fewer or more grazing views see
    d_views, d_prior = (views_only - base)[seen].norm(dim=-1), (prior - base)[seen].norm(dim=-1)
    assert bool((d_prior <= d_views + 1e-6).all()) and float(d_prior.mean()) < 0.9 * float(d_views.mean())


def test_prior_beats_views_alone_on_a_distorted_shape(example_object):
    """Why ``w_prior`` is on: on a shape the backbone got wrong, the views paint colours where the
    wrong surface lies, each view differently, while the backbone's colours sit on that surface.
    On the lion at the backbone's realistic defaults (fewer faces, smaller views), the default
    prior's colours are nearer to the scan's own at the 24 evaluation views than the views'
    alone (PSNR of the renders; measured 16.52 -> 16.55 dB. The lion gains least of the objects
    measured: +0.24 dB on the mean of the 12 development objects, docs/appearance.md)."""
    from fancy123.eval.protocol import protocol_cameras, render_views
    from fancy123.metrics.image import psnr

    cfg = SimulatedBackboneConfig(object=str(example_object), remesh_faces=12000, input_res=64, view_res=160)
    out = simulated_backbone(cfg, StageContext(progress=False))
    state, gt = out.state, out.ground_truth
    cams = protocol_cameras(state.convention, 96, (0.0, 15.0, 30.0), 8)
    truth = render_views(gt, cams)[..., :3]
    fast = {"opt_res": 80, "iterations": 40}
    score = {}
    for w in (0.0, AppearanceConfig().w_prior):
        mesh = appearance_enhancer(_copy(state), {**fast, "w_prior": w}, StageContext(progress=False)).mesh
        score[w] = float(psnr(render_views(mesh, cams)[..., :3], truth))
    assert score[AppearanceConfig().w_prior] > score[0.0] + 0.01, score


# Two layouts unlike InstantMesh's (the real ones live in the backbone plugins, which core tests
# do not need): 4 perspective views in a row, absolute azimuths (LGM-like), and 6 orthographic
# views on grey including top and bottom (CRM-like).
_IDENTITY = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
# Other view layouts (LGM-like perspective row, CRM-like orthographic grey tiles with top and
# bottom views); the azimuth stays relative, so the simulated object is posed as in the layouts
# these tests were written for (an absolute azimuth keeps the scan's own pose instead).
OTHER_CONVENTIONS = {
    "perspective_row": replace(INSTANTMESH, name="test_perspective_row", elevations=(0, 0, 0, 0),
                               azimuths=(0, 90, 180, 270), distance=1.5, fov_y_deg=49.1, view_res=256,
                               grid=(1, 4), input_distance=1.5, input_fov_y_deg=49.1,
                               mesh_to_project=_IDENTITY),
    "orthographic_grey": replace(INSTANTMESH, name="test_orthographic_grey", elevations=(0, -89.9, 0, 0, 89.9, 0),
                                 azimuths=(-90, 0, 180, 90, 0, 0), distance=2.0, fov_y_deg=None, ortho_extent=1.0,
                                 view_res=256, background=(127 / 255,) * 3, grid=(1, 6), input_distance=2.0,
                                 input_fov_y_deg=None, mesh_to_project=_IDENTITY,
                                 foreground_ratio=1.0),
}


@pytest.mark.parametrize("layout", sorted(OTHER_CONVENTIONS))
def test_other_conventions(example_object, layout):
    conv = OTHER_CONVENTIONS[layout]
    with registered_conventions(conv):
        state = _sim(example_object, convention=conv.name, view_res=72, remesh_faces=4000, mv_warp_px=1.5)
        ctx = StageContext(progress=False)
        ghost = unproject_enhancer(_copy(state), None, ctx).artifacts["mv_disagreement"]
        out = appearance_enhancer(_copy(state), OmegaConf.create({"iterations": 30}), ctx)
    assert out.artifacts["mv_disagreement"] < ghost


def test_no_views_is_a_clear_error(warped_state):
    state = _copy(warped_state)
    state.views = None
    with pytest.raises(InputError, match="needs multiview images"):
        appearance_enhancer(state, None, StageContext(progress=False))


def test_warp_conventions():
    imgs = torch.rand(2, 3, 24, 32)
    zero = torch.zeros(2, 5, 5, 2)
    torch.testing.assert_close(warp(imgs, zero), imgs)
    # a constant offset of one pixel right samples the next column: I'(p) = I(p + d)
    one = zero.clone()
    one[..., 0] = 1.0
    torch.testing.assert_close(warp(imgs, one)[..., :-1], imgs[..., 1:])
    # offsets are in pixels of a larger view: scale 2 halves them
    two = zero.clone()
    two[..., 1] = 2.0
    torch.testing.assert_close(warp(imgs, two, scale=2.0)[..., :-1, :], imgs[..., 1:, :])
    assert dense_field(one, (24, 32)).shape == (2, 24, 32, 2)
    cfg = AppearanceConfig()
    assert grid_size(cfg, 320) == 20 and grid_size(cfg, 160) == 10 and grid_size(cfg, 2048) == 20


def test_settings_are_checked(warped_state):
    ctx = StageContext(progress=False)
    with pytest.raises(ConfigError, match=r"enhancers.appearance.grid=1: must be an integer >= 2"):
        appearance_enhancer(_copy(warped_state), OmegaConf.create({"grid": 1}), ctx)
    with pytest.raises(ConfigError, match=r"enhancers.appearance.w_consensus: unknown setting"):
        appearance_enhancer(_copy(warped_state), {"w_consensus": 0.1}, ctx)
    assert all(doc for *_, doc in documented(AppearanceConfig))


def test_samples_read_their_named_channels(warped_state):
    """With zero fields each point set reads the (opt-res) source images at its own points."""
    views = warped_state.views
    s = Samples.build(warped_state.mesh, views, AppearanceConfig(opt_res=64, w_normal=1.0))  # normals sampled only when used
    n, (oh, ow) = len(views), s.size
    assert s.grid == grid_size(AppearanceConfig(), views.images.shape[1])
    pair, fg, band = s.lookup(torch.zeros(n, s.grid, s.grid, 2))
    src = torch.nn.functional.interpolate(views.images.permute(0, 3, 1, 2), size=(oh, ow), mode="bilinear",
                                          align_corners=False, antialias=True)

    def at(image, pos):  # (N, C, h, w) at pixel centres (N, K, 2) -> (N, K, C)
        x, y = pos[..., 0].long(), pos[..., 1].long()
        return image[torch.arange(n)[:, None], :, y, x]

    ok = s.foreground.ok
    torch.testing.assert_close(fg[ok], at(s.foreground.image, s.foreground.pos)[ok], atol=1e-5, rtol=0)
    torch.testing.assert_close(fg[..., s.foreground.RGB][ok], at(src[:, :3], s.foreground.pos)[ok], atol=1e-5, rtol=0)
    torch.testing.assert_close(fg[..., s.foreground.ALPHA][ok], at(src[:, 3:], s.foreground.pos)[ok][:, 0],
                               atol=1e-5, rtol=0)
    assert views.normals is not None and fg.shape[-1] == 7
    torch.testing.assert_close(s.foreground.mesh_normal[ok].norm(dim=-1), torch.ones(int(ok.sum())))
    live = s.band.ok > 0
    torch.testing.assert_close(band[..., s.band.ALPHA][live], at(src[:, 3:], s.band.pos)[live][:, 0], atol=1e-5, rtol=0)
    # the (view, vertex) pairs read RGB and the eroded foreground (a 0/1 mask, sampled bilinearly)
    assert pair.shape[-1] == 4 and bool((s.pairs.weight > 0).any())
    fgv = pair[..., s.pairs.FOREGROUND][s.pairs.weight > 0]
    assert float(fgv.min()) >= 0 and float(fgv.max()) <= 1 and bool((fgv > 0.999).any())
