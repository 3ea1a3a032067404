"""The simulated backbone on the bundled scan, at low resolution: each defect on, off, alone
and drawn from its own stream; the ground truth kept out of the state."""
import dataclasses

import numpy as np
import pytest
import torch

from fancy123.backbones import defects, view_defects
from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import RunResult, StageContext
from fancy123.config import ConfigError, validate
from fancy123.conventions import get_convention
from fancy123.io.images import alpha_from_background, load_mv_views, merge_grid, save_image
from fancy123.io.mesh import load_gso_object
from fancy123.metrics.image import psnr, silhouette_iou
from fancy123.render import render_normals, render_rgba
from fancy123.state import InputError

SMALL = dict(remesh_faces=3000, view_res=96, input_res=64)
# every defect off
NONE = dict(mv_warp_px=0.0, mv_warp_fine_px=0.0, mv_color_jitter=0.0, mv_detail_noise=0.0,
            normal_residual_px=0.0, normal_noise_deg=0.0, geometry_smooth=0.0, flatten=0.0, distort=0.0,
            blur=0.0)
# what each defect changes: "images", "normals", "vertices", "colors"
AFFECTS = {
    "mv_warp_px": {"images", "normals"},
    "mv_warp_fine_px": {"images", "normals"},
    "mv_color_jitter": {"images"},
    "mv_detail_noise": {"images"},
    "normal_residual_px": {"normals"},
    "normal_noise_deg": {"normals"},
    "geometry_smooth": {"vertices"},
    "flatten": {"vertices"},
    "distort": {"vertices"},
    "blur": {"colors"},
}


def run(**params) -> RunResult:
    return simulated_backbone(SimulatedBackboneConfig(**{**SMALL, **params}), StageContext())


def outputs(r: RunResult) -> dict[str, torch.Tensor]:
    s = r.state
    return {"images": s.views.images, "normals": s.views.normals, "vertices": s.mesh.vertices,
            "colors": s.mesh.vertex_colors}


@pytest.fixture(scope="module")
def default_small():
    return run()


@pytest.fixture(scope="module")
def clean_small():
    return run(**NONE)


def test_outputs_and_frame_facts(default_small):
    out = default_small
    s = out.state
    assert s.input_camera is None and s.convention == "instantmesh"
    assert s.input_image.shape == (64, 64, 4)
    assert s.views.images.shape == (6, 96, 96, 4) and s.views.normals.shape == (6, 96, 96, 3)
    assert s.mesh.vertex_colors.shape == (s.mesh.num_vertices, 3)
    assert 2000 < s.mesh.num_faces < 4500  # near remesh_faces
    s.mesh.validate("simulated")
    cam = out.eval_info["input_camera"]
    assert torch.allclose(cam.centers[0], torch.tensor([0.0, 0.0, 4.0]), atol=1e-5)
    assert out.ground_truth.texture is not None


def test_deterministic_per_seed(default_small):
    again = run()
    for key, value in outputs(default_small).items():
        assert torch.equal(value, outputs(again)[key]), key
    other = run(seed=1)
    for key in ("images", "normals", "vertices"):
        assert not torch.allclose(outputs(default_small)[key], outputs(other)[key]), key
    assert torch.equal(default_small.state.input_image, other.state.input_image)  # the input stays clean


def test_all_defects_off_reproduce_the_truth(clean_small):
    s, info = clean_small.state, clean_small.eval_info
    clean = info["mv_clean_images"]
    assert torch.equal(s.views.rgb, view_defects.quantize_8bit(clean[..., :3]))
    assert torch.equal(s.views.normals, info["mv_true_normals"])
    assert torch.equal(s.mesh.vertices, info["undistorted_vertices"])
    gt_colors = defects.transfer_colors(clean_small.ground_truth, info["undistorted_vertices"].numpy())
    assert torch.allclose(s.mesh.vertex_colors, gt_colors.clamp(0, 1))
    for key in ("mv_warp_fields", "normal_warp_fields"):
        assert torch.equal(info[key], torch.zeros_like(info[key]))


@pytest.mark.parametrize("key", sorted(AFFECTS))
def test_each_defect_is_on_by_default_off_at_zero_and_draws_alone(key, default_small):
    """Default run vs the same run with only ``key`` at 0: what the defect affects changes
    (measured on renders or images), everything else is bit-identical (its own stream)."""
    off = run(**{key: 0.0})
    a, b = outputs(default_small), outputs(off)
    for name in a:
        if name in AFFECTS[key]:
            assert not torch.allclose(a[name], b[name], atol=1e-4), (key, name)
        else:
            assert torch.equal(a[name], b[name]), (key, name)
    cams = default_small.state.views.cameras
    with torch.no_grad():
        if "images" in AFFECTS[key]:
            assert psnr(a["images"][..., :3], b["images"][..., :3]) < 50, key  # 8-bit rounding: ~59 dB
        if "normals" in AFFECTS[key]:
            fg = (a["normals"].norm(dim=-1) > 0.5) & (b["normals"].norm(dim=-1) > 0.5)
            ang = torch.rad2deg(torch.acos((a["normals"] * b["normals"]).sum(-1).clamp(-1, 1)))[fg]
            assert float(ang.mean()) > 1.0, key
        if "vertices" in AFFECTS[key]:
            na = render_normals(default_small.state.mesh, cams)
            nb = render_normals(off.state.mesh, cams)
            fg = (na.norm(dim=-1) > 0.5) & (nb.norm(dim=-1) > 0.5)
            ang = torch.rad2deg(torch.acos((na * nb).sum(-1).clamp(-1, 1)))[fg]
            assert float(ang.mean()) > 1.0, key
        if "colors" in AFFECTS[key]:
            ra = render_rgba(default_small.state.mesh, cams)[..., :3]
            rb = render_rgba(off.state.mesh, cams)[..., :3]
            assert psnr(ra, rb) < 50, key


def test_warps_smooth_plus_fine_and_images_show_them(default_small):
    info = default_small.eval_info
    smooth, fine, total = info["mv_warp_smooth"], info["mv_warp_fine"], info["mv_warp_fields"]
    rms = lambda d: d.square().sum(-1).mean((1, 2)).sqrt()  # noqa: E731
    assert torch.allclose(rms(smooth), torch.full((6,), 3.0), rtol=1e-4)
    assert torch.allclose(rms(fine), torch.full((6,), 1.0), rtol=1e-4)
    assert torch.equal(total, smooth + fine)
    # the views are the unwarped views (same colour defects: own streams) warped by the field
    unwarped = run(mv_warp_px=0.0, mv_warp_fine_px=0.0).state.views.rgb
    rewarped = view_defects.warp_images(unwarped, total)
    err = (default_small.state.views.rgb - rewarped).abs()
    assert float(err.max()) <= 1.5 / 255  # only the 8-bit rounding differs
    assert float((unwarped - rewarped).abs().max()) > 0.2


def test_normal_maps_carry_their_view_warp_a_residual_and_noise(default_small):
    info = default_small.eval_info
    # the residual warp is independent of the view's warp, about normal_residual_px (1 px)
    extra = info["normal_warp_fields"] - info["mv_warp_fields"]
    assert 0.6 < float(extra.square().sum(-1).mean().sqrt()) < 1.6
    # without noise and residual the normal maps are the true normals warped by the view's field
    plain = run(normal_residual_px=0.0, normal_noise_deg=0.0)
    expected = torch.nn.functional.normalize(
        view_defects.warp_images(info["mv_true_normals"], info["mv_warp_fields"]), dim=-1, eps=1e-12)
    assert torch.allclose(plain.state.views.normals, expected, atol=1e-5)
    # the noise alone: RMS tilt about normal_noise_deg on the foreground
    noisy = run(**{**NONE, "normal_noise_deg": 5.0}).state.views.normals
    true = info["mv_true_normals"]
    fg = true.norm(dim=-1) > 0.5
    ang = torch.rad2deg(torch.acos((noisy * true).sum(-1).clamp(-1, 1)))[fg]
    assert 4.5 < float(ang.square().mean().sqrt()) < 5.5


def test_alpha_comes_from_the_background_as_the_mesh_backbone_reads_it(default_small, tmp_path):
    s = default_small.state
    conv = get_convention(s.convention)
    assert torch.equal(s.views.alpha, alpha_from_background(s.views.rgb, conv.background))
    # the grid saved as the backbone would write it and read by the mesh backbone's loader
    # gives back exactly these views, alpha included
    save_image(merge_grid(s.views.rgb, *conv.grid), tmp_path / "grid.png")
    assert torch.equal(load_mv_views(tmp_path / "grid.png", conv), s.views.images)
    # not the exact coverage
    cover = default_small.eval_info["mv_clean_images"][..., 3]
    assert not torch.allclose(s.views.alpha, cover, atol=0.05)


def test_shape_defects(clean_small):
    v0 = clean_small.state.mesh.vertices
    faces = clean_small.state.mesh.faces
    # flattening: the depth range along the input view (+Z here) shrinks by the factor
    flat = run(**{**NONE, "flatten": 0.1}).state.mesh.vertices
    depth = lambda v: float(v[:, 2].max() - v[:, 2].min())  # noqa: E731
    assert depth(flat) == pytest.approx(0.9 * depth(v0), rel=1e-5)
    assert torch.allclose(flat[:, :2], v0[:, :2])
    # smoothing: moves the surface (relief gone) but keeps the enclosed volume
    smooth = run(**{**NONE, "geometry_smooth": 0.08}).state.mesh.vertices  # coarse test mesh: edges ~0.05
    vol = lambda v: defects.signed_volume(v.double().numpy(), faces.numpy())  # noqa: E731
    assert vol(smooth) == pytest.approx(vol(v0), rel=1e-6)
    assert float((smooth - v0).norm(dim=-1).mean()) > 0.003
    # rougher normals before than after: the smoothed surface's normals vary less between neighbours
    e = faces[:, [0, 1]]
    def roughness(v):
        n = clean_small.state.mesh.with_(vertices=v).vertex_normals()
        return float((n[e[:, 0]] - n[e[:, 1]]).norm(dim=-1).mean())
    assert roughness(smooth) < 0.8 * roughness(v0)
    # distortion: the silhouette at the input camera no longer matches the ground truth
    bent = run(**{**NONE, "distort": 0.3}).state.mesh
    cam = clean_small.eval_info["input_camera"]
    with torch.no_grad():
        gt_a = render_rgba(clean_small.ground_truth, cam)[..., 3]
        iou_clean = silhouette_iou(render_rgba(clean_small.state.mesh, cam)[..., 3], gt_a)
        iou_bent = silhouette_iou(render_rgba(bent, cam)[..., 3], gt_a)
    assert iou_bent < iou_clean - 0.1


def test_blur_low_passes_colours(clean_small):
    sharp = clean_small.state.mesh
    soft = run(**{**NONE, "blur": 0.05}).state.mesh
    assert torch.equal(sharp.vertices, soft.vertices)
    assert soft.vertex_colors.std(0).mean() < 0.9 * sharp.vertex_colors.std(0).mean()
    assert torch.allclose(soft.vertex_colors.mean(0), sharp.vertex_colors.mean(0), atol=0.02)


def _tensors(obj, seen=None):
    """Every tensor reachable from a dataclass / mapping / sequence."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, torch.Tensor):
        yield obj
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            yield from _tensors(getattr(obj, f.name), seen)
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _tensors(v, seen)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _tensors(v, seen)


def _shares_memory(state, result) -> bool:
    truth = list(_tensors(result.eval_info)) + list(_tensors(result.ground_truth))
    ptrs = {t.untyped_storage().data_ptr() for t in truth if t.numel()}
    return any(t.numel() and t.untyped_storage().data_ptr() in ptrs for t in _tensors(state))


def test_ground_truth_never_reaches_the_state(default_small, clean_small):
    out = default_small
    # no state tensor is (a view of) a truth tensor, even with every defect off
    assert not _shares_memory(out.state, out) and not _shares_memory(clean_small.state, clean_small)
    assert out.state.input_camera is None and not out.state.artifacts
    info = out.eval_info
    s = out.state
    # nothing in the state equals the truth it was made from
    assert not torch.allclose(s.views.normals, info["mv_true_normals"], atol=1e-3)
    exact = torch.nn.functional.normalize(view_defects.warp_images(info["mv_true_normals"], info["mv_warp_fields"]),
                                          dim=-1, eps=1e-12)
    assert not torch.allclose(s.views.normals, exact, atol=1e-2)  # not registrable to the truth exactly
    assert not torch.allclose(s.views.alpha, info["mv_clean_images"][..., 3], atol=1e-2)
    assert not torch.allclose(s.mesh.vertices, info["undistorted_vertices"], atol=1e-2)
    gt_mv = render_rgba(out.ground_truth, s.views.cameras)[..., :3]
    assert psnr(s.views.rgb, gt_mv) < 35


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


def test_object_radius_sets_the_size_in_the_backbones_frame(clean_small):
    """A convention framing objects at radius 0.5 (as LGM's views do) gets the same shape at half
    the size (the defects stay relative to the object), and its pictures are that half-size
    ground truth seen by its own cameras."""
    from fancy123.conventions import framed_radius
    from fancy123.testing import registered_conventions

    conv = dataclasses.replace(get_convention("instantmesh"), name="half_frame", object_radius=0.5)
    with registered_conventions(conv):
        half = run(convention="half_frame", **NONE)
    assert float(half.ground_truth.vertices.norm(dim=-1).max()) == pytest.approx(0.5, rel=1e-5)
    torch.testing.assert_close(half.state.mesh.vertices, clean_small.state.mesh.vertices * 0.5, atol=1e-6, rtol=0)
    assert torch.allclose(half.state.views.cameras.centers.norm(dim=-1), torch.tensor(4.0))  # the real cameras
    assert torch.allclose(half.eval_info["input_camera"].centers.norm(dim=-1), torch.tensor(4.0))
    seen = render_rgba(half.ground_truth, half.state.views.cameras)[..., 3]
    assert silhouette_iou(seen, half.eval_info["mv_clean_images"][..., 3]) > 0.99
    seen_input = render_rgba(half.ground_truth, half.eval_info["input_camera"])[0, ..., 3]
    assert silhouette_iou(seen_input, half.state.input_image[..., 3]) > 0.99
    # half the size: about a quarter of the coverage of the unit-radius frame
    ratio = float(half.state.views.images[..., 3].mean() / clean_small.state.views.images[..., 3].mean())
    assert 0.2 < ratio < 0.3
    # a sphere of framed_radius spans the stated part of the view height
    assert framed_radius(4.0, 30.0, 1.0) == pytest.approx(4.0 * np.sin(np.radians(15.0)))


def test_bad_parameters_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        run(object=str(tmp_path / "missing"))
    for key, value, accepts in (("distort", 0.5, "< 0.5"), ("distort", -0.1, ">= 0"), ("remesh_faces", 50, ">= 100"),
                                ("mv_warp_px", float("nan"), "finite"), ("view_res", 8, ">= 16"),
                                ("flatten", 1.0, "< 1"), ("normal_noise_deg", 90.0, "<= 45"),
                                ("mv_warp_fine_px", -1.0, ">= 0"), ("normal_noise_scale", 0.0, "> 0")):
        with pytest.raises(ConfigError, match=f"^backbone.{key}=.*: must be .*{accepts}"):
            validate({key: value}, SimulatedBackboneConfig, "backbone")
