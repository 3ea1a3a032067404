"""Bad geometry and bad calls: behind the camera, degenerate triangles, empty views, errors."""
import numpy as np
import pytest
import torch

from fancy123.cameras import Cameras
from fancy123.render import (TorchRenderer, antialias, interpolate, nvdiffrast_available, rasterize,
                             render_depth, render_rgba)
from fancy123.render.raycast import embree_triangle_ids, id_agreement, pixel_rays
from fancy123.state import Mesh


def ground_plane(n=8, y=-0.5, z0=-6.0, z1=8.0, half=3.0):
    """A gridded floor under a camera at z=4, extending behind it."""
    xs = torch.linspace(-half, half, n + 1)
    zs = torch.linspace(z0, z1, n + 1)
    gx, gz = torch.meshgrid(xs, zs, indexing="ij")
    verts = torch.stack([gx, torch.full_like(gx, y), gz], -1).reshape(-1, 3)
    faces = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            faces += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return verts, torch.tensor(faces)


def test_mesh_partly_behind_the_camera_matches_ray_casting():
    verts, faces = ground_plane()
    cams = Cameras.from_orbit([0.0], [0.0], 4.0, 48, fov_y_deg=60.0)
    cols = torch.rand(verts.shape[0], 3)
    v = verts.clone().requires_grad_()
    c = cols.clone().requires_grad_()
    img = render_rgba(Mesh(v, faces, vertex_colors=c), cams)
    img.sum().backward()
    assert torch.isfinite(img).all() and torch.isfinite(v.grad).all() and torch.isfinite(c.grad).all()
    rast = rasterize(cams.to_clip(verts), faces, 48)
    ref = embree_triangle_ids(verts, faces, cams)
    assert (ref >= 0).sum() > 300
    # ids can differ on the diagonal shared edges; the covered region must agree
    assert id_agreement(rast.tri_id.numpy(), ref) > 0.97
    assert np.array_equal(rast.tri_id.numpy() >= 0, ref >= 0)
    # depth: ray-plane intersection distance along the view axis
    depth = render_depth(Mesh(verts, faces), cams)[0]
    origin, direction = pixel_rays(cams)
    t = (-0.5 - origin[0, :, 1]) / direction[0, :, 1]
    hit = origin[0] + t[:, None] * direction[0]
    expect = (4.0 - hit[:, 2]).reshape(48, 48)
    fg = rast.mask[0].numpy()
    assert np.allclose(depth.numpy()[fg], expect[fg], rtol=1e-4)


def test_mesh_entirely_behind_the_camera_renders_empty(device):
    verts, faces = ground_plane(z0=5.0, z1=9.0)
    verts[:, 1] = 0.0
    cams = Cameras.from_orbit([0.0], [0.0], 4.0, 16, fov_y_deg=60.0, device=device)
    img = render_rgba(Mesh(verts, faces).to(device), cams)
    assert torch.equal(img[..., 3].cpu(), torch.zeros(1, 16, 16))


def test_degenerate_triangles_never_give_nan(device):
    verts = torch.tensor([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0],
                          [0.2, 0.2, 0.1], [0.2, 0.2, 0.1], [-0.3, 0.1, 0.2], [0.3, 0.1, 0.2]], device=device)
    faces = torch.tensor([[0, 1, 2], [3, 4, 3], [3, 4, 5], [5, 6, 5], [0, 0, 0], [5, 6, 3]], device=device)
    for kind in ({"fov_y_deg": 40.0}, {"ortho_extent": 1.0}):
        # seen from the side, the non-degenerate triangles are edge-on too
        cams = Cameras.from_orbit([0.0, 0.0, 90.0], [0.0, 90.0, 0.0], 3.0, 24, device=device, **kind)
        v = verts.clone().requires_grad_()
        c = torch.rand(7, 3, device=device, requires_grad=True)
        img = render_rgba(Mesh(v, faces, vertex_colors=c), cams)
        (img ** 2).sum().backward()
        assert torch.isfinite(img).all() and torch.isfinite(v.grad).all() and torch.isfinite(c.grad).all()
        assert img[0, ..., 3].sum() > 10


def test_empty_view_and_empty_mesh(device):
    verts = torch.tensor([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]], device=device)
    verts = verts + torch.tensor([10.0, 0, 0], device=device)
    faces = torch.tensor([[0, 1, 2]], device=device)
    cams = Cameras.from_orbit([0.0, 0.0], [0.0, 30.0], 3.0, 16, fov_y_deg=40.0, device=device)
    v = verts.clone().requires_grad_()
    img = render_rgba(Mesh(v, faces), cams, background=(0.2, 0.3, 0.4))
    assert torch.allclose(img[..., :3], torch.tensor([0.2, 0.3, 0.4], device=device).expand(2, 16, 16, 3))
    img.sum().backward()
    assert v.grad is None or torch.equal(v.grad, torch.zeros_like(v))
    rast = rasterize(cams.to_clip(verts), torch.zeros(0, 3, dtype=torch.int64, device=device), 16)
    assert (rast.tri_id == -1).all() and rast.bary.shape == (2, 16, 16, 3)


def test_mismatched_inputs_raise_clear_errors():
    verts = torch.tensor([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]])
    faces = torch.tensor([[0, 1, 2]])
    cams = Cameras.from_orbit([0.0, 0.0], [0.0, 30.0], 3.0, 16, fov_y_deg=40.0)
    clip = cams.to_clip(verts)
    rast = rasterize(clip, faces, 16)
    with pytest.raises(ValueError, match="out of range"):
        rasterize(clip, torch.tensor([[0, 1, 3]]), 16)
    with pytest.raises(ValueError, match=r"\(N, V, 4\)"):
        rasterize(clip[..., :3], faces, 16)
    with pytest.raises(ValueError, match="views"):
        interpolate(torch.rand(3, 3, 2), rast, faces)
    with pytest.raises(ValueError, match="vertices"):
        interpolate(torch.rand(2, 2), rast, faces)
    with pytest.raises(ValueError, match="triangles"):
        interpolate(torch.rand(3, 2), rast, torch.tensor([[0, 1, 2], [0, 2, 1]]))
    with pytest.raises(ValueError, match="color"):
        antialias(torch.rand(2, 8, 8, 3), rast, clip, faces)
    with pytest.raises(ValueError, match="clip"):
        antialias(torch.rand(2, 16, 16, 3), rast, clip[:1], faces)


def test_bundled_object_ids_match_embree_at_instantmesh_views(example_object):
    from fancy123.conventions import get_convention
    from fancy123.io.mesh import load_gso_object
    mesh = load_gso_object(example_object)
    cams = get_convention("instantmesh").mv_cameras(res=160)
    rast = TorchRenderer().rasterize(cams.to_clip(mesh.vertices), mesh.faces, cams.resolution)
    ref = embree_triangle_ids(mesh.vertices, mesh.faces, cams)
    assert (ref >= 0).sum() > 0.15 * ref.size
    assert id_agreement(rast.tri_id.numpy(), ref) >= 0.99


def test_nvdiffrast_backend_matches_torch():
    if not nvdiffrast_available() or not torch.cuda.is_available():
        pytest.skip("nvdiffrast backend needs the nvdiffrast package and a CUDA GPU")
    from fancy123.render import NvdiffrastRenderer
    verts, faces = ground_plane()
    cams = Cameras.from_orbit([10.0], [20.0], 4.0, 32, fov_y_deg=60.0).to("cuda")
    mesh = Mesh(verts.cuda(), faces.cuda(), vertex_colors=torch.rand(verts.shape[0], 3).cuda())
    a = render_rgba(mesh, cams, renderer=NvdiffrastRenderer())
    b = render_rgba(mesh, cams)
    assert (a - b).abs().mean() < 0.01


def test_nvdiffrast_backend_error_without_package():
    if nvdiffrast_available():
        pytest.skip("nvdiffrast is installed")
    from fancy123.render import NvdiffrastRenderer
    with pytest.raises(RuntimeError, match="nvdiffrast"):
        NvdiffrastRenderer()
