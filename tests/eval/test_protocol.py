"""Sanity of the evaluation protocol on a real scan."""
import torch

from fancy123.eval.protocol import Evaluator, protocol_cameras
from fancy123.io import load_gso_object
from fancy123.metrics.image import psnr, ssim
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


def test_ground_truth_against_itself_is_perfect(example_object, weights_dir):
    gt = load_gso_object(example_object)
    scores, renders = _evaluator(gt).score(gt)
    assert renders.shape == (24, 96, 96, 4)
    assert scores["psnr"] > 40 and scores["lpips"] < 0.01 and scores["ssim"] > 0.999
    assert scores["cd"] < 1e-4 and scores["fscore"] == 1.0
    assert scores["input_iou"] > 0.999 and scores["input_psnr"] > 40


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
    assert bad["cd"] == good["cd"]  # same geometry
