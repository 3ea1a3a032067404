"""rasterize / interpolate / texture against analytic cases and finite differences."""
import math

import pytest
import torch

from fancy123.cameras import Cameras
from fancy123.render import interpolate, rasterize, render_depth, render_normals, render_rgba, texture
from fancy123.state import Mesh


def pixel_centres(h, w, dtype=torch.float64):
    """NDC (x, y) of pixel centres, (H, W) each; row 0 = top."""
    r, c = torch.meshgrid(torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij")
    return (2 * c + 1) / w - 1, 1 - (2 * r + 1) / h


def planar_bary(p, tri):
    """Screen-space barycentrics of points p (..., 2) in triangle tri (3, 2)."""
    a, b, c = tri
    den = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
    l1 = ((p[..., 0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (p[..., 1] - a[1])) / den
    l2 = ((b[0] - a[0]) * (p[..., 1] - a[1]) - (p[..., 0] - a[0]) * (b[1] - a[1])) / den
    return torch.stack([1 - l1 - l2, l1, l2], -1)


def test_single_triangle_orthographic_clip(device):
    h, w = 12, 16
    tri = torch.tensor([[-0.8, -0.7], [0.9, -0.5], [-0.2, 0.85]], dtype=torch.float64)
    z = torch.tensor([0.1, -0.3, 0.5], dtype=torch.float64)
    clip = torch.cat([tri, z[:, None], torch.ones(3, 1, dtype=torch.float64)], -1)[None]
    faces = torch.tensor([[0, 1, 2]])
    rast = rasterize(clip.to(device), faces.to(device), (h, w))
    tri_id, bary, zndc = rast.tri_id.cpu(), rast.bary.cpu(), rast.zndc.cpu()
    px, py = pixel_centres(h, w)
    b = planar_bary(torch.stack([px, py], -1), tri)
    inside = (b > 0).all(-1)
    assert torch.equal(tri_id[0] >= 0, inside)
    assert tri_id[0][inside].eq(0).all() and tri_id[0][~inside].eq(-1).all()
    assert torch.allclose(bary[0][inside], b[inside], atol=1e-6)
    assert torch.allclose(zndc[0][inside], (b[inside] * z).sum(-1), atol=1e-6)
    assert zndc[0][~inside].eq(1.0).all()
    assert bary[0][~inside].eq(0).all()


def test_perspective_correct_barycentrics_on_tilted_plane(device):
    """Interpolated world positions must lie on the pixel's ray and on the plane (screen-linear
    interpolation of a tilted plane would not)."""
    cams = Cameras.from_orbit([0.0], [0.0], 3.0, 24, fov_y_deg=40.0, dtype=torch.float64, device=device)
    # a square tilted 60 degrees about X, through the origin
    s, c = math.sin(math.radians(60)), math.cos(math.radians(60))
    verts = torch.tensor([[-1, -c, -s], [1, -c, -s], [1, c, s], [-1, c, s]], dtype=torch.float64, device=device) * 0.6
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]], device=device)
    clip = cams.to_clip(verts)
    rast = rasterize(clip, faces, cams.resolution)
    assert rast.mask.sum() > 50
    pos = interpolate(verts, rast, faces)[0][rast.mask[0]]       # (P, 3)
    normal = torch.tensor([0.0, -s, c], dtype=torch.float64, device=device)
    assert (pos @ normal).abs().max() < 1e-9                       # on the plane
    px, _ = cams.project(pos)
    rows, cols = torch.nonzero(rast.mask[0], as_tuple=True)
    assert torch.allclose(px[0], torch.stack([cols + 0.5, rows + 0.5], -1).to(px), atol=1e-6)  # on the ray
    # depth: camera at z=3 looking down -z, so depth = 3 - z
    assert torch.allclose(render_depth(Mesh(verts, faces), cams)[0][rast.mask[0]], 3 - pos[:, 2], atol=1e-9)


@pytest.mark.parametrize("kind", ["perspective", "orthographic"])
def test_quad_at_known_depth(kind, device):
    opts = dict(fov_y_deg=30.0) if kind == "perspective" else dict(ortho_extent=1.0)
    cams = Cameras.from_orbit([0.0, 0.0], [0.0, 90.0], 4.0, (20, 30), **opts)
    d = 0.25  # quad facing the first camera at world z = d: depth 4 - d
    verts = torch.tensor([[-0.5, -0.5, d], [0.5, -0.5, d], [0.5, 0.5, d], [-0.5, 0.5, d]])
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    mesh = Mesh(verts, faces)
    depth = render_depth(mesh.to(device), cams.to(device)).cpu()
    fg = depth[0] > 0
    assert torch.allclose(depth[0][fg], torch.full_like(depth[0][fg], 4 - d), atol=1e-5)
    # pixel coverage of the quad matches its projected extent
    px, _ = cams.project(verts)
    x0, x1 = px[0, :, 0].min(), px[0, :, 0].max()
    y0, y1 = px[0, :, 1].min(), px[0, :, 1].max()
    cols = torch.arange(30) + 0.5
    rows = torch.arange(20) + 0.5
    expect = ((rows[:, None] > y0) & (rows[:, None] < y1)) & ((cols[None] > x0) & (cols[None] < x1))
    assert torch.equal(fg, expect)
    # the second camera sees the quad edge-on: nothing or a sliver, never NaN
    assert torch.isfinite(depth).all()
    assert (depth[1] > 0).sum() <= 2 * 20


def test_shared_edges_are_watertight():
    """A fan of triangles around a centre covers every pixel inside exactly once (no holes)."""
    k = 17
    ang = torch.linspace(0, 2 * math.pi, k + 1)[:-1].double()
    verts = torch.cat([torch.zeros(1, 2, dtype=torch.float64), 0.9 * torch.stack([ang.cos(), ang.sin()], -1)])
    clip = torch.cat([verts, torch.zeros(k + 1, 1, dtype=torch.float64),
                      torch.ones(k + 1, 1, dtype=torch.float64)], -1)[None]
    faces = torch.tensor([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])
    rast = rasterize(clip, faces, 64)
    # pixels strictly inside the polygon (away from its outer boundary) must all be covered
    px, py = pixel_centres(64, 64)
    r = torch.sqrt(px ** 2 + py ** 2)
    inner = r < 0.9 * math.cos(math.pi / k) - 0.02
    assert (rast.tri_id[0][inner] >= 0).all()


def test_gradcheck_interpolate_wrt_clip_and_attr(device):
    torch.manual_seed(0)
    cams = Cameras.from_orbit([10.0], [20.0], 3.0, 10, fov_y_deg=45.0, dtype=torch.float64, device=device)
    verts = torch.tensor([[-0.7, -0.6, 0.1], [0.8, -0.4, -0.2], [0.0, 0.8, 0.3], [0.6, 0.6, -0.5]],
                         dtype=torch.float64, device=device)
    faces = torch.tensor([[0, 1, 2], [1, 3, 2]], device=device)
    clip0 = cams.to_clip(verts).detach()
    rast = rasterize(clip0, faces, 10)  # ids fixed: gradcheck perturbs far less than a pixel
    weights = torch.rand(1, 10, 10, 3, dtype=torch.float64, device=device)

    def f(clip, col):
        r = rasterize(clip, faces, 10)
        assert torch.equal(r.tri_id, rast.tri_id)
        return ((interpolate(col, r, faces) * weights).sum(), (r.zndc * weights[..., 0]).sum())

    clip = clip0.clone().requires_grad_()
    col = torch.rand(4, 3, dtype=torch.float64, device=device, requires_grad=True)
    assert torch.autograd.gradcheck(f, (clip, col), eps=1e-6, atol=1e-5)


def test_interpolate_per_view_and_shared_attributes(device):
    cams = Cameras.from_orbit([0.0, 30.0], [0.0, 45.0], 3.0, 16, fov_y_deg=40.0, device=device)
    verts = torch.tensor([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.6, 0.0]], device=device)
    faces = torch.tensor([[0, 1, 2]], device=device)
    rast = rasterize(cams.to_clip(verts), faces, 16)
    col = torch.eye(3, device=device)
    shared = interpolate(col, rast, faces)
    per_view = interpolate(torch.stack([col, 2 * col]), rast, faces)
    assert torch.allclose(per_view[0], shared[0]) and torch.allclose(per_view[1], 2 * shared[1])
    assert torch.allclose(shared.sum(-1)[rast.mask], torch.ones(int(rast.mask.sum()), device=device), atol=1e-5)
    assert shared[~rast.mask].eq(0).all()


def test_texture_orientation_and_bilinear(device):
    tex = torch.arange(4 * 6 * 1, dtype=torch.float64, device=device).view(4, 6, 1)
    # texel (row i, col j) centre: u = (j + .5) / 6, v = 1 - (i + .5) / 4 (v origin at the bottom)
    i, j = torch.meshgrid(torch.arange(4.0, dtype=torch.float64, device=device),
                          torch.arange(6.0, dtype=torch.float64, device=device), indexing="ij")
    uv = torch.stack([(j + 0.5) / 6, 1 - (i + 0.5) / 4], -1)
    assert torch.allclose(texture(tex, uv), tex)
    # halfway between two texels in a row: their mean
    mid = texture(tex, torch.tensor([[1.0 / 6, 1 - 0.5 / 4]], dtype=torch.float64, device=device))
    assert torch.allclose(mid, (tex[0, 0] + tex[0, 1]) / 2)
    # wrap vs clamp at the left border
    edge = torch.tensor([[0.0, 1 - 0.5 / 4]], dtype=torch.float64, device=device)
    assert torch.allclose(texture(tex, edge, "wrap"), (tex[0, 0] + tex[0, 5]) / 2)
    assert torch.allclose(texture(tex, edge, "clamp"), tex[0, 0])
    t = torch.rand(5, 7, 2, dtype=torch.float64, device=device, requires_grad=True)
    u = (torch.rand(3, 4, 2, dtype=torch.float64, device=device) * 0.8 + 0.1).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: texture(a, b), (t, u), eps=1e-6, atol=1e-5)


def test_render_normals_of_sphere(device):
    import trimesh
    sph = trimesh.creation.icosphere(4, radius=0.8)
    mesh = Mesh(torch.tensor(sph.vertices, dtype=torch.float32), torch.tensor(sph.faces, dtype=torch.int64)).to(device)
    cams = Cameras.from_orbit([20.0, -10.0], [30.0, 200.0], 3.0, 32, fov_y_deg=40.0, device=device)
    world = render_normals(mesh, cams, "world")
    pos = interpolate(mesh.vertices, rasterize(cams.to_clip(mesh.vertices), mesh.faces, 32), mesh.faces)
    fg = world.norm(dim=-1) > 0
    assert torch.allclose(world.norm(dim=-1)[fg], torch.ones(int(fg.sum()), device=device), atol=1e-5)
    cos = (world * torch.nn.functional.normalize(pos, dim=-1)).sum(-1)[fg]
    assert cos.min() > 0.995
    cam = render_normals(mesh, cams, "camera")
    # the centre pixel sees the sphere head-on: camera-space normal +z
    assert cam[:, 16, 16, 2].min() > 0.99
    # visible normals face the camera
    assert (cam[..., 2][fg] > -1e-3).all()


def test_render_rgba_vertex_colours_and_background(device):
    verts = torch.tensor([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]])
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    mesh = Mesh(verts, faces, vertex_colors=torch.tensor([[1.0, 0, 0]]).expand(4, 3).contiguous())
    cams = Cameras.from_orbit([0.0], [0.0], 2.0, 16, ortho_extent=1.0, device=device)
    img = render_rgba(mesh.to(device), cams, background=(0.0, 0.0, 1.0), antialias=False).cpu()
    assert img.shape == (1, 16, 16, 4)
    assert torch.allclose(img[0, 8, 8], torch.tensor([1.0, 0, 0, 1]))
    assert torch.allclose(img[0, 0, 0], torch.tensor([0.0, 0, 1, 0]))
    # the quad spans [-0.5, 0.5]: pixels 4..11 in each direction
    assert int(img[0, ..., 3].sum()) == 64


def test_numba_texture_lookup_matches_texture():
    from fancy123.render.cpu.texture import texture_bilinear
    torch.manual_seed(0)
    tex = torch.rand(5, 7, 3, dtype=torch.float64)
    uv = torch.rand(200, 2, dtype=torch.float64) * 1.4 - 0.2
    for boundary in ("wrap", "clamp"):
        got = torch.from_numpy(texture_bilinear(tex.numpy(), uv.numpy(), boundary == "wrap"))
        assert torch.allclose(got, texture(tex, uv, boundary), atol=1e-12)


def test_ids_do_not_depend_on_how_faces_are_split_over_threads(example_object):
    """One part per view and several parts merged give the same id image, also where
    coplanar duplicate faces tie in depth (the lower face id wins, as in face order)."""
    import numpy as np
    from fancy123.io.mesh import load_gso_object
    from fancy123.render.cpu import raster as cpu_raster
    mesh = load_gso_object(example_object)
    faces = torch.cat([mesh.faces, mesh.faces.flip(0)])  # every face twice: exact depth ties
    cams = Cameras.from_orbit([20.0], [30.0], 4.0, 96, fov_y_deg=30.0)
    clip = cams.to_clip(mesh.vertices).numpy()
    f32 = faces.to(torch.int32).numpy()
    scr, front = cpu_raster.project_vertices(clip, 96, 96)
    results = []
    for parts in (1, 2, 3):
        depth_p, id_p, _ = cpu_raster.raster_parts(clip, scr, front, f32, 96, 96, parts, 64, 8)
        ids = id_p[0] if parts == 1 else cpu_raster.merge_parts(depth_p, id_p, 8)[0]
        results.append(np.asarray(ids[0]))
    fg = results[0] >= 0
    assert fg.sum() > 1000
    assert (results[0][fg] < mesh.num_faces).all()  # ties go to the first copy
    for other in results[1:]:
        np.testing.assert_array_equal(other, results[0])


def test_ids_do_not_depend_on_winding(example_object):
    """Faces turned away from the camera are drawn in a second pass behind a depth reject; the
    id image is still exactly that of one pass in face order: the same for the mesh and its
    inside-out copy, and on exact ties between a face and a coplanar copy of the opposite
    winding the lower id wins, whichever of the two is turned away."""
    import numpy as np
    from fancy123.io.mesh import load_gso_object
    from fancy123.render.cpu import raster as cpu_raster
    mesh = load_gso_object(example_object)
    cams = Cameras.from_orbit([20.0, -35.0], [30.0, 200.0], 4.0, 128, fov_y_deg=30.0)
    clip = cams.to_clip(mesh.vertices).numpy()
    f = mesh.faces.to(torch.int32).numpy()
    inside_out = np.ascontiguousarray(f[:, ::-1])
    ids, depth = cpu_raster.triangle_ids(clip, f, 128, 128)
    assert (ids >= 0).sum() > 5000
    for faces in (inside_out, np.concatenate([f, inside_out]), np.concatenate([inside_out, f])):
        got, got_depth = cpu_raster.triangle_ids(clip, np.ascontiguousarray(faces), 128, 128)
        np.testing.assert_array_equal(got, ids)  # ties keep the first copy: ids below F
        np.testing.assert_array_equal(got_depth, depth)


def test_exact_depth_ties_keep_the_lower_id_in_the_turned_away_pass():
    """Squares facing the camera at one constant depth, so that every pixel ties: a small
    inside-out square listed first wins its pixels over a large square of the other winding
    listed after it (the large one fills the small one's bounding box at the same depth, so
    the depth reject of the second pass must not drop a tie); listed after, it loses them."""
    import numpy as np
    from fancy123.render.cpu import raster as cpu_raster
    # clip coordinates with w = 1: NDC depth exactly 0.3 everywhere; at 12 x 12 pixels the
    # small square covers 3 x 3 pixels, few enough for the reject to look at its box
    def square(h):
        return [[-h, -h, 0.3, 1.0], [h, -h, 0.3, 1.0], [h, h, 0.3, 1.0], [-h, h, 0.3, 1.0]]
    clip = np.array([square(0.25) + square(0.75)], np.float32)
    ccw = np.array([[0, 1, 2], [0, 2, 3]], np.int32)  # counter-clockwise in NDC: facing the camera
    small_cw, large_ccw = np.ascontiguousarray(ccw[:, ::-1]), ccw + 4
    for faces, small_wins in ((np.concatenate([small_cw, large_ccw]), True),
                              (np.concatenate([large_ccw, small_cw]), False)):
        ids, depth = cpu_raster.triangle_ids(clip, np.ascontiguousarray(faces, np.int32), 12, 12)
        small = (faces[ids[0]][..., 0] < 4) & (ids[0] >= 0)
        assert (ids[0] >= 0).sum() == 9 * 9
        assert small.sum() == (3 * 3 if small_wins else 0)
        assert (depth[0][ids[0] >= 0] == np.float32(0.3)).all()
