"""Silhouette antialiasing: coverage, gradients vs finite differences, caching."""
import math

import numpy as np

import torch

from fancy123.cameras import Cameras
from fancy123.render import (TorchRenderer, antialias, composite_rgba, interpolate, rasterize, render_alpha,
                             render_rgba)
from fancy123.render.antialias import face_neighbours
from fancy123.state import Mesh


def ortho_clip(xy: torch.Tensor) -> torch.Tensor:
    """(V, 2) NDC positions -> (1, V, 4) orthographic clip coordinates at z = 0."""
    z = torch.zeros(xy.shape[0], 1, dtype=xy.dtype, device=xy.device)
    return torch.cat([xy, z, torch.ones_like(z)], -1)[None]


def aa_coverage(clip, faces, res):
    rast = rasterize(clip, faces, res)
    return antialias(rast.mask[..., None].to(clip.dtype), rast, clip, faces)[..., 0]


def tri_area_px(xy, res):
    p = (xy + 1) * res / 2
    a, b, c = p
    return 0.5 * abs(float((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])))


def test_antialiased_coverage_is_close_to_the_area(device):
    xy = torch.tensor([[-0.71, -0.63], [0.77, -0.41], [-0.13, 0.69]], dtype=torch.float64, device=device)
    faces = torch.tensor([[0, 1, 2]], device=device)
    res = 32
    hard = rasterize(ortho_clip(xy), faces, res).mask.sum().item()
    soft = aa_coverage(ortho_clip(xy), faces, res).sum().item()
    area = tri_area_px(xy, res)
    assert abs(soft - area) / area < 0.005
    assert abs(hard - area) > 0  # the hard mask is quantised; the soft one tracks the true area


def test_silhouette_gradient_matches_finite_difference(device):
    torch.manual_seed(1)
    xy = torch.tensor([[-0.71, -0.63], [0.77, -0.41], [-0.13, 0.69], [0.6, 0.55]], dtype=torch.float64, device=device)
    faces = torch.tensor([[0, 1, 2], [1, 3, 2]], device=device)
    res = 24
    target = torch.rand(1, res, res, dtype=torch.float64, device=device)

    def loss(p):
        return ((aa_coverage(ortho_clip(p), faces, res) - target) ** 2).sum()

    p = xy.clone().requires_grad_()
    loss(p).backward()
    grad = p.grad
    eps = 1e-5  # far below a pixel: no pixel centre changes side
    fd = torch.zeros_like(xy)
    for i in range(4):
        for j in range(2):
            d = torch.zeros_like(xy)
            d[i, j] = eps
            fd[i, j] = (loss(xy + d) - loss(xy - d)) / (2 * eps)
    assert torch.allclose(grad, fd, rtol=1e-4, atol=1e-6)
    assert grad.abs().sum() > 0


def test_moving_an_edge_outward_grows_the_mask_by_its_length(device):
    """d(sum of coverage)/d(shift of a vertical edge) ~ its length in pixels, sign +."""
    res = 40
    xy = torch.tensor([[-0.5, -0.6], [0.31, -0.6], [0.31, 0.6], [-0.5, 0.6]], dtype=torch.float64, device=device)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]], device=device)
    p = xy.clone().requires_grad_()
    aa_coverage(ortho_clip(p), faces, res).sum().backward()
    # moving the right edge (vertices 1, 2) right by dx NDC adds dx * res / 2 * height_px pixels
    height_px = 1.2 * res / 2
    d_right = (p.grad[1, 0] + p.grad[2, 0]).item()
    assert math.isclose(d_right, height_px * res / 2, rel_tol=0.05)
    d_left = (p.grad[0, 0] + p.grad[3, 0]).item()
    assert math.isclose(d_left, -height_px * res / 2, rel_tol=0.05)
    # a real finite step of half a pixel agrees too
    step = torch.zeros_like(xy)
    step[[1, 2], 0] = 0.5 * 2 / res
    grown = aa_coverage(ortho_clip(xy + step), faces, res).sum() - aa_coverage(ortho_clip(xy), faces, res).sum()
    assert math.isclose(grown.item(), 0.5 * height_px, rel_tol=0.05)


def test_interior_edges_are_not_blended(device):
    """Two coplanar triangles of one quad: the shared diagonal is no silhouette."""
    xy = torch.tensor([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]], dtype=torch.float64, device=device)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]], device=device)
    clip = ortho_clip(xy)
    rast = rasterize(clip, faces, 16)
    col = torch.where(rast.tri_id[..., None] == 0, 1.0, 0.0).to(torch.float64).expand(-1, -1, -1, 2)
    out = antialias(col, rast, clip, faces)
    assert torch.equal(out, col)  # the quad's outline lies on pixel boundaries: nothing to blend either
    nbr = face_neighbours(faces)
    assert nbr.tolist() == [[-1, -1, 1], [0, -1, -1]]


def test_perspective_mesh_gradients_and_cached_rerender(example_object):
    from fancy123.io.mesh import load_gso_object
    mesh = load_gso_object(example_object)
    cams = Cameras.from_orbit([20.0, -10.0], [30.0, 150.0], 4.0, 64, fov_y_deg=30.0)
    colors = torch.rand(mesh.num_vertices, 3)
    v = mesh.vertices.clone().requires_grad_()
    c = colors.clone().requires_grad_()
    img = render_rgba(Mesh(v, mesh.faces, vertex_colors=c), cams)
    assert torch.isfinite(img).all()
    img.sum().backward()
    assert torch.isfinite(v.grad).all() and v.grad.abs().sum() > 0
    assert torch.isfinite(c.grad).all() and c.grad.abs().sum() > 0
    # fixed geometry, changing colours: re-use the raster, same result as a fresh render
    clip = cams.to_clip(mesh.vertices)
    rast = rasterize(clip, mesh.faces, 64)
    for k in range(2):
        col = colors * (k + 1) / 2
        rgb = interpolate(col, rast, mesh.faces)
        m = rast.mask[..., None].float()
        again = antialias(torch.cat([rgb * m + (1 - m), m], -1), rast, clip, mesh.faces)
        fresh = render_rgba(mesh.with_(vertex_colors=col, uv=None, texture=None), cams)
        assert torch.allclose(again, fresh, atol=1e-6)
    alpha = render_alpha(mesh, cams)
    assert torch.allclose(alpha, fresh[..., 3], atol=1e-6)
    assert (alpha > 0).sum() > (alpha == 1).sum()  # some partially covered pixels


def test_cpu_kernels_match_the_torch_reference(example_object, device):
    """The renderer with the numba kernels (CPU) and the one with the plain torch reference (on
    ``device``: what CUDA runs) give the same ids, images and gradients through the four ops."""
    from fancy123.io.mesh import load_gso_object
    mesh = load_gso_object(example_object)
    cams = Cameras.from_orbit([20.0, -10.0], [30.0, 150.0], 4.0, 48, fov_y_deg=30.0)
    cols = torch.rand(mesh.num_vertices, 3, dtype=torch.float64)
    verts = mesh.vertices.double()
    target = torch.rand(2, 48, 48, 4, dtype=torch.float64)
    results = []
    for r, dev in ((TorchRenderer(), "cpu"), (TorchRenderer(cpu_kernels=False), device)):
        v = verts.to(dev).requires_grad_()
        c = cols.to(dev).requires_grad_()
        faces = mesh.faces.to(dev)
        cam64 = Cameras(cams.world_to_cam.double(), cams.projection.double(), cams.resolution, cams.kind).to(dev)
        clip = cam64.to_clip(v)
        rast = r.rasterize(clip, faces, 48)
        rgb = r.interpolate(c, rast, faces)
        m = rast.mask[..., None].double()
        img = r.antialias(torch.cat([rgb * m + (1 - m), m], -1), rast, clip, faces)
        tgt = target.to(dev)
        loss = ((img - tgt) ** 2).sum() + (rast.zndc * tgt[..., 0]).sum()
        loss.backward()
        results.append([x.cpu() for x in (rast.tri_id, img.detach(), v.grad, c.grad)])
    assert results[0][1][..., 3].sum() > 100 and results[0][2].abs().max() > 0
    assert torch.equal(results[0][0], results[1][0])
    for a, b in zip(*results):
        assert torch.allclose(a.double(), b.double(), rtol=1e-7, atol=1e-9)


def test_one_pass_render_rgba_matches_the_four_op_composition(example_object, device):
    """render_rgba's one-pass CPU path (foreground-only shading, numba composite + blend; for
    vertex colours one autograd node for the whole render) gives the same images and gradients
    as rasterize/interpolate/texture/antialias composed, with the CPU kernels and with the
    torch reference (on ``device``), with and without antialiasing."""
    from fancy123.io.mesh import load_gso_object
    mesh = load_gso_object(example_object)
    cams = Cameras.from_orbit([20.0, -10.0], [30.0, 150.0], 4.0, 40, fov_y_deg=30.0)
    cam64 = Cameras(cams.world_to_cam.double(), cams.projection.double(), cams.resolution, cams.kind)
    torch.manual_seed(0)
    target = torch.rand(2, 40, 40, 4, dtype=torch.float64)
    kinds = {"colours": dict(vertex_colors=torch.rand(mesh.num_vertices, 3, dtype=torch.float64), uv=None, texture=None),
             # float64 UVs: the reference interpolates in the attribute's dtype, the kernel in the promoted one
             "texture": dict(vertex_colors=None, uv=mesh.uv.double()), "grey": dict(vertex_colors=None, uv=None, texture=None)}
    cases = [(name, kw, True) for name, kw in kinds.items()] + [("colours", kinds["colours"], False)]
    kernels, reference = TorchRenderer(), TorchRenderer(cpu_kernels=False)

    def one_pass(m, bg, aa):
        return render_rgba(m, cam64, background=bg, antialias=aa, renderer=kernels)

    def composed(r):
        def render(m, bg, aa):
            cam = cam64.to(m.device)
            clip = cam.to_clip(m.vertices)
            return composite_rgba(r, m, r.rasterize(clip, m.faces, cam.resolution), clip, bg, aa)
        return render

    for name, kw, aa in cases:
        results = []
        for render, dev in ((one_pass, "cpu"), (composed(kernels), "cpu"), (composed(reference), device)):
            m = mesh.with_(**kw).to(dev)
            v = m.vertices.double().requires_grad_()
            m = m.with_(vertices=v, **{k: getattr(m, k).double().clone().requires_grad_()
                                       for k in ("vertex_colors", "texture") if getattr(m, k) is not None})
            leaves = [v] + [x for x in (m.vertex_colors, m.texture) if x is not None]
            img = render(m, (0.2, 0.5, 1.0), aa)
            ((img - target.to(dev)) ** 2).sum().backward()
            results.append([x.cpu() for x in [img.detach()] + [x.grad for x in leaves]])
        assert len(results[0]) == (2 if name == "grey" else 3)
        assert results[0][1].abs().max() > 0
        for other in results[1:]:
            for a, b in zip(results[0], other):
                assert torch.allclose(a, b, rtol=1e-7, atol=1e-9), name


def test_bary_backward_chunk_splits_agree(example_object):
    """The barycentric backward gives the same vertex gradients however the foreground list is
    split into chunks: at view boundaries, inside views (the chunk starting inside a view writes
    it privately), or not at all."""
    from fancy123.io.mesh import load_gso_object
    from fancy123.render.cpu import barycentrics
    mesh = load_gso_object(example_object)
    cams = Cameras.from_orbit([20.0, -10.0, 5.0], [30.0, 150.0, 250.0], 4.0, 40, fov_y_deg=30.0)
    cams = Cameras(cams.world_to_cam.double(), cams.projection.double(), cams.resolution, cams.kind)
    clip = cams.to_clip(mesh.vertices.double())
    rast = rasterize(clip, mesh.faces, 40)
    table = clip.reshape(-1, 4).contiguous().numpy()
    fg = rast.fg_pix.numpy()
    num_v = clip.shape[1]
    bary, zndc = rast.fg_bary.detach().numpy(), rast.fg_zndc.detach().numpy()
    rng = np.random.default_rng(0)
    g_bary, g_z = rng.random(bary.shape), rng.random(zndc.shape)
    args = (table, rast.corner_index(rast.faces).numpy(), fg, 40, 40, bary, zndc, g_bary, g_z, True)
    results = []
    for k in (1, 2, 3, 7):
        bounds, priv_view, priv_end = barycentrics.pixel_chunks(fg, 1600, num_v, k)
        if k == 7:
            assert (priv_view >= 0).sum() >= 4  # chunks starting inside views
        results.append(barycentrics.bary_bwd(*args, bounds, priv_view, priv_end, num_v))
    at_views = np.searchsorted(fg, np.array([0, 1, 3]) * 1600).astype(np.int64)
    results.append(barycentrics.bary_bwd(*args, at_views, np.full(2, -1, np.int64), at_views[:-1].copy(), num_v))
    assert np.abs(results[0]).max() > 0
    for r in results[1:]:
        np.testing.assert_allclose(r, results[0], rtol=1e-10, atol=1e-12)
