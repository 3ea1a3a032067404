"""Sanity of the evaluation protocol on a real scan."""
import math

import torch

from fancy123.eval.protocol import Evaluator, protocol_cameras
from fancy123.io import load_gso_object
from fancy123.metrics.image import PSNR_CAP, psnr, ssim
from fancy123.metrics.lpips import lpips_alex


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
    assert 0 < exact["cd"] < 1e-4 and exact["fscore"] == 1.0
    # every metric ranks the poses in order (geometry included: moved vertices are scored anew)
    assert PSNR_CAP > small["psnr"] > large["psnr"] and small["input_psnr"] > large["input_psnr"]
    assert exact["ssim"] > small["ssim"] > large["ssim"] and small["lpips"] < large["lpips"]
    assert exact["cd"] < small["cd"] < large["cd"] and exact["fscore"] >= small["fscore"] >= large["fscore"]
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
