"""sample_points / FixedBilinear against torch's grid_sample (values and gradients)."""
import torch
import torch.nn.functional as F

from fancy123.sampling import FixedBilinear, sample_points


def _grid_sample_ref(table, pos):
    n, c, h, w = table.shape
    scale = torch.tensor([2.0 / w, 2.0 / h], dtype=pos.dtype)
    grid = ((pos + 0.5) * scale - 1)[:, None]
    return F.grid_sample(table, grid, mode="bilinear", padding_mode="border", align_corners=False)[:, :, 0].permute(0, 2, 1)


def test_sample_points_matches_grid_sample_including_the_border():
    torch.manual_seed(0)
    table = torch.rand(3, 5, 17, 23, dtype=torch.float64)
    # inside, on pixel centres, and beyond every border (clamped: zero gradient there)
    pos = torch.cat([torch.rand(3, 200, 2, dtype=torch.float64) * torch.tensor([22.0, 16.0]),
                     torch.rand(3, 50, 2, dtype=torch.float64) * 40 - 10,
                     torch.randint(0, 16, (3, 20, 2)).double()], 1)
    g_out = torch.rand(3, pos.shape[1], 5, dtype=torch.float64)
    results = []
    for fn in (sample_points, _grid_sample_ref):
        p = pos.clone().requires_grad_()
        out = fn(table, p)
        (out * g_out).sum().backward()
        results.append((out.detach(), p.grad))
    torch.testing.assert_close(results[0][0], results[1][0], rtol=1e-12, atol=1e-12)
    # on exact pixel centres the one-sided slope is a convention; compare off them
    off = (pos.frac() != 0).all(-1, keepdim=True).expand_as(pos)
    torch.testing.assert_close(results[0][1][off], results[1][1][off], rtol=1e-9, atol=1e-12)
    assert results[0][1].abs().sum() > 0


def test_sample_points_rejects_bad_shapes():
    import pytest
    with pytest.raises(ValueError, match="sample_points needs"):
        sample_points(torch.rand(2, 3, 8, 8), torch.rand(3, 5, 2))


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
