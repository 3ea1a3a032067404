"""The ``appearance`` enhancer on a real scanned object at low resolution (simulated backbone,
geometry exact: ``distort=0``), against direct unprojection."""
import pytest
import torch
from omegaconf import OmegaConf

from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.enhancers.appearance import DEFAULTS, appearance_enhancer, dense_field, grid_size, warp
from fancy123.enhancers.unproject import unproject_enhancer
from fancy123.state import InputError, State

LOW = {"view_res": 128, "remesh_faces": 12000, "input_res": 64, "distort": 0.0, "blur": 0.0}
FAST = {"opt_res": 96}


def _sim(example_object, **over):
    cfg = OmegaConf.create({"object": str(example_object), **LOW, **over})
    return simulated_backbone(cfg, StageContext(progress=False)).state


def _copy(s: State) -> State:
    return State(input_image=s.input_image, mesh=s.mesh.clone(), convention=s.convention, views=s.views)


@pytest.fixture(scope="module")
def warped_state(example_object):
    return _sim(example_object, mv_warp_px=2.0)


def test_appearance_makes_views_agree(warped_state, tmp_path):
    ctx = StageContext(progress=False, out_dir=tmp_path, stage_index=1)
    ghost = unproject_enhancer(_copy(warped_state), None, ctx).artifacts["mv_disagreement"]
    out = appearance_enhancer(_copy(warped_state), OmegaConf.create(FAST), ctx)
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
    out = appearance_enhancer(_copy(state), OmegaConf.create(FAST), ctx)
    diff = (out.mesh.vertex_colors - direct.mesh.vertex_colors).abs()
    # the fields drift a little even then (the re-render of vertex colours is blurrier than the
    # images; a fraction of a pixel), far below the 2 px warps this stage undoes
    assert float(diff.mean()) < 0.02, float(diff.mean())
    assert out.artifacts["appearance_field_rms_px"] < 0.6
    assert abs(out.artifacts["mv_disagreement"] - direct.artifacts["mv_disagreement"]) < 5e-3


def test_zero_iterations_is_direct_unprojection(warped_state):
    ctx = StageContext(progress=False)
    direct = unproject_enhancer(_copy(warped_state), None, ctx)
    # the same foreground threshold as the unproject enhancer (245/255; the config rounds it to 0.96)
    cfg = OmegaConf.create({"iterations": 0, "alpha_threshold": 245 / 255})
    out = appearance_enhancer(_copy(warped_state), cfg, ctx)
    torch.testing.assert_close(out.mesh.vertex_colors, direct.mesh.vertex_colors, atol=1e-5, rtol=0)


@pytest.mark.parametrize("convention", ["lgm", "crm"])
def test_other_conventions(example_object, convention):
    state = _sim(example_object, convention=convention, view_res=72, remesh_faces=4000, mv_warp_px=1.5)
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
    assert grid_size(DEFAULTS, 320) == 20 and grid_size(DEFAULTS, 160) == 10 and grid_size(DEFAULTS, 2048) == 20
