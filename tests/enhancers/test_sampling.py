"""FixedBilinear against torch's grid_sample (values and gradients), CPU and torch paths."""
import torch
import torch.nn.functional as F

from fancy123.enhancers.appearance.field import FixedBilinear


def test_fixed_bilinear_matches_grid_sample_align_corners():
    torch.manual_seed(1)
    g = 7
    grids = torch.rand(2, g, g, 2, dtype=torch.float64, requires_grad=True)
    pos = torch.rand(2, 300, 2, dtype=torch.float64) * (g - 1)
    pos[:, :5] = torch.tensor([[0.0, 0.0], [g - 1.0, g - 1.0], [g - 1.0, 0.0], [-1.0, 3.0], [9.0, 2.5]])
    fixed = FixedBilinear(pos, g)
    out = fixed(grids)
    norm = (2 * pos.clamp(0, g - 1) / (g - 1) - 1)[:, None]
    ref = F.grid_sample(grids.permute(0, 3, 1, 2), norm, mode="bilinear", padding_mode="border",
                        align_corners=True)[:, :, 0].permute(0, 2, 1)
    torch.testing.assert_close(out, ref, rtol=1e-12, atol=1e-12)
    w = torch.rand_like(out)
    g1, = torch.autograd.grad((out * w).sum(), grids)
    g2, = torch.autograd.grad((ref * w).sum(), grids)
    torch.testing.assert_close(g1, g2, rtol=1e-12, atol=1e-12)


def test_fixed_bilinear_torch_path_matches_the_numba_path():
    """The gather path other devices take gives the CPU kernel's values and gradients."""
    torch.manual_seed(2)
    g = 5
    fixed = FixedBilinear(torch.rand(3, 100, 2, dtype=torch.float64) * (g - 1), g)
    base = torch.rand(3, g, g, 2, dtype=torch.float64)
    out = []
    for fn in (fixed.numba, fixed.gather):
        grids = base.clone().requires_grad_()
        vals = fn(grids)
        (vals * torch.arange(vals.numel(), dtype=vals.dtype).view_as(vals)).sum().backward()
        out.append((vals.detach(), grids.grad))
    torch.testing.assert_close(out[0][0], out[1][0])
    torch.testing.assert_close(out[0][1], out[1][1])
