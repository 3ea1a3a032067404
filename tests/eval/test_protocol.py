"""Sanity of the evaluation protocol on a real scan; compositing at silhouette pixels;
geometry metrics from plugins."""
import math

import torch

from fancy123.eval.protocol import WHITE, Evaluator, on_white, protocol_cameras, render_views
from fancy123.io import load_gso_object
from fancy123.metrics.image import PSNR_CAP, psnr, ssim
from fancy123.metrics.lpips import lpips_alex
from fancy123.state import Mesh


def _evaluator(gt, res=96):
    cams = protocol_cameras("instantmesh", res)
    assert len(cams) == 24
    inp_cam = protocol_cameras("instantmesh", res)[0]
    from fancy123.render import render_rgba
    with torch.no_grad():
        inp = render_rgba(gt, inp_cam)[0]
    return Evaluator(gt, cams, inp, inp_cam, {"psnr": psnr, "ssim": ssim, "lpips": lpips_alex},
                     samples=100_000)


def _turned(mesh, degrees):
    """The mesh rotated about Y (a pose error every metric should see)."""
    a = math.radians(degrees)
    rot = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    return mesh.with_(vertices=mesh.vertices @ rot.T)


def test_scores_get_worse_with_the_size_of_a_pose_error(example_object, weights_dir):
    gt = load_gso_object(example_object)
    ev = _evaluator(gt)
    (exact, renders), (small, _), (large, _) = (ev.score(_turned(gt, d)) for d in (0, 3, 10))
    assert renders.shape == (24, 96, 96, 4)
    # the ground truth itself: identical renders (the PSNR cap), two independent samplings of one surface
    assert exact["psnr"] == PSNR_CAP and exact["input_iou"] == 1.0 and exact["lpips"] < 1e-6
    assert 0 < exact["cd"] < 1e-4 and exact["fscore"] == 1.0 and exact["normal_err"] < 1e-6
    # every metric ranks the poses in order (geometry included: moved vertices are scored anew)
    assert PSNR_CAP > small["psnr"] > large["psnr"] and small["input_psnr"] > large["input_psnr"]
    assert exact["ssim"] > small["ssim"] > large["ssim"] and small["lpips"] < large["lpips"]
    assert exact["cd"] < small["cd"] < large["cd"] and exact["fscore"] >= small["fscore"] >= large["fscore"]
    assert 0 < small["normal_err"] < large["normal_err"]
    assert 1.0 > small["input_iou"] > large["input_iou"]


def test_blurred_copy_scores_worse_on_every_appearance_metric(example_object, weights_dir):
    gt = load_gso_object(example_object)
    tex = gt.texture.permute(2, 0, 1)[None]
    k = torch.ones(3, 1, 9, 9) / 81
    blurred = torch.nn.functional.conv2d(torch.nn.functional.pad(tex, (4, 4, 4, 4), mode="replicate"), k, groups=3)
    copy = gt.with_(texture=blurred[0].permute(1, 2, 0))
    ev = _evaluator(gt)
    good, _ = ev.score(gt)
    bad, _ = ev.score(copy)
    assert bad["psnr"] < good["psnr"] and bad["ssim"] < good["ssim"] and bad["lpips"] > good["lpips"]
    assert bad["input_psnr"] < good["input_psnr"] and bad["input_iou"] == good["input_iou"]  # same silhouette


COLOUR = (0.2, 0.4, 0.6)


def _slanted_square(colour=COLOUR, tilt_deg=20.0):
    """A flat square of one vertex colour, facing +Z and turned in its plane so its edges cross
    pixels at every fraction."""
    a = math.radians(tilt_deg)
    corners = torch.tensor([[-0.6, -0.6, 0.0], [0.6, -0.6, 0.0], [0.6, 0.6, 0.0], [-0.6, 0.6, 0.0]])
    rot = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])
    return Mesh(corners @ rot.T, torch.tensor([[0, 1, 2], [0, 2, 3]]), torch.tensor([colour] * 4))


def test_a_half_covered_edge_pixel_is_half_object_half_white():
    square = _slanted_square()
    cams = protocol_cameras("instantmesh", 48)
    inp_cam = cams[0]
    straight = torch.cat([torch.tensor(COLOUR).expand(48, 48, 3), render_views(square, inp_cam)[0, ..., 3:]], -1)
    ev = Evaluator(square, cams, straight, inp_cam, {"psnr": psnr}, geometry_metrics={}, normal_metrics={},
                   input_background=None)
    alpha = ev.gt_renders[0, ..., 3]
    edge = (alpha - 0.5).abs().argmin()
    a = float(alpha.flatten()[edge])
    assert 0.3 < a < 0.7, a  # a silhouette pixel about half covered
    expected = torch.tensor(COLOUR) * a + (1 - a)  # over white, composited once
    assert torch.allclose(ev.gt_images[0].reshape(-1, 3)[edge], expected, atol=1e-5)
    # the render's colour is on white already: swapping a white background for white keeps it
    assert torch.equal(on_white(ev.gt_renders, WHITE), ev.gt_renders[..., :3])
    # a straight-alpha picture of the same square, composited once, matches the render exactly
    scores, _ = ev.score(square)
    assert scores["psnr"] == PSNR_CAP and scores["input_psnr"] == PSNR_CAP and scores["input_iou"] == 1.0


def test_on_white_swaps_a_grey_background_for_white():
    grey = (0.5, 0.5, 0.5)
    a = torch.tensor([0.0, 0.5, 1.0])[:, None]
    c = torch.tensor(COLOUR)
    on_grey = torch.cat([a * c + (1 - a) * 0.5, a], -1)  # what render_rgba gives on grey
    assert torch.allclose(on_white(on_grey, grey), a * c + (1 - a), atol=1e-6)
    assert torch.allclose(on_white(torch.cat([c.expand(3, 3), a], -1), None), a * c + (1 - a), atol=1e-6)


def test_geometry_metric_plugins_are_called_once_per_geometry(example_object):
    gt = load_gso_object(example_object)
    calls = []

    def extent_ratio(pred, target):
        """A plugin's geometry metric: ratio of the bounding-box diagonals."""
        calls.append(pred.num_vertices)
        diag = lambda m: float((m.vertices.max(0).values - m.vertices.min(0).values).norm())  # noqa: E731
        return diag(pred) / diag(target)

    extent_ratio.kind = "geometry"
    cams = protocol_cameras("instantmesh", 32)
    ev = Evaluator(gt, cams, render_views(gt, cams[0])[0], cams[0], {}, geometry_metrics={"extent": extent_ratio})
    assert ev.score(gt)[0]["extent"] == 1.0
    recoloured = gt.with_(texture=1 - gt.texture)  # appearance only: the geometry's scores are reused
    assert ev.score(recoloured)[0]["extent"] == 1.0 and len(calls) == 1
    scaled = gt.with_(vertices=gt.vertices * 1.5)
    assert abs(ev.score(scaled)[0]["extent"] - 1.5) < 1e-5 and len(calls) == 2
    # two vertices swapped: the same float sums and first vertex, but a new geometry
    v = gt.vertices.clone()
    j = int((v - v[1]).norm(dim=1).argmax())
    v[[1, j]] = v[[j, 1]]
    ev.score(gt.with_(vertices=v))
    assert len(calls) == 3
