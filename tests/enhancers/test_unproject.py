"""Unprojection on the bundled scan: round trip, disagreement, propagation, gradients, modes."""
import numpy as np
import pytest
import torch
import trimesh

from fancy123.backbones.view_defects import SMOOTH_CYCLES, warp_fields, warp_images
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.enhancers.unproject import UnprojectConfig, unproject_enhancer
from fancy123.io.mesh import load_gso_object
from fancy123.metrics.image import psnr
from fancy123.render import render_depth, render_rgba
from fancy123.state import InputError, Mesh, State, Views
from fancy123.unprojection import UnprojectionPlan, mesh_graph, propagate_colors, unproject_views

RES = 160
ERODE = 1  # the MV pass erodes 3 px at 320 px; scaled to this resolution


def subdivide_textured(mesh: Mesh, times: int) -> Mesh:
    attr = np.concatenate([mesh.vertices.numpy(), mesh.uv.numpy()], 1)
    faces = mesh.faces.numpy()
    for _ in range(times):
        attr, faces = trimesh.remesh.subdivide(attr, faces)
    return Mesh(torch.tensor(attr[:, :3], dtype=torch.float32), torch.tensor(faces),
                uv=torch.tensor(attr[:, 3:], dtype=torch.float32), texture=mesh.texture)


@pytest.fixture(scope="module")
def scene(example_object):
    mesh = subdivide_textured(load_gso_object(example_object), 1)  # 31k faces hold the colour detail
    cams = get_convention("instantmesh").mv_cameras(RES)
    with torch.no_grad():
        images = render_rgba(mesh, cams)
        depth = render_depth(mesh, cams)
    plan = UnprojectionPlan.build(mesh, cams, erode_px=ERODE, depth=depth)
    plan.depth = depth  # reused by tests that build variants
    return mesh, cams, images, plan


def test_round_trip_reproduces_the_renders(scene):
    mesh, cams, images, plan = scene
    colors = plan.colors(images)
    assert colors.shape == (mesh.num_vertices, 3)
    assert torch.isfinite(colors).all()
    coloured = mesh.with_(vertex_colors=colors.clamp(0, 1), uv=None, texture=None)
    with torch.no_grad():
        again = render_rgba(coloured, cams)
    assert psnr(again[..., :3], images[..., :3]) >= 30.0
    fg = images[..., 3] > 0
    assert psnr(again[..., :3], images[..., :3], mask=fg) >= 25.0
    # the convenience wrapper gives the same colours
    same = unproject_views(mesh, Views(images, cams), erode_px=ERODE)
    assert torch.allclose(same.vertex_colors, colors.clamp(0, 1), atol=1e-6)


def test_visibility_and_weights(scene):
    mesh, cams, images, plan = scene
    w = plan.view_weights(images)
    assert (w >= 0).all() and (w <= 1).all()
    # nothing is seen from behind: weight only where the normal faces the camera
    cos = (cams.view_directions(mesh.vertices) * mesh.vertex_normals()[None]).sum(-1)
    assert (cos[w > 0] >= 0.05).all()
    # occluded vertices are rejected: some front-facing vertices inside the silhouette are hidden
    front_facing = cos > 0.3
    assert ((w == 0) & front_facing & plan.foreground(images)).any()
    assert 0.5 < float((w.sum(0) > 0).float().mean()) < 1.0


def test_bilinear_sampling_not_truncation(scene):
    mesh, cams, _, plan = scene
    # a horizontal ramp whose value at pixel centre (c + 0.5) is (c + 0.5) / W: bilinear
    # sampling returns exactly x / W at the vertex's continuous position
    w = cams.resolution[1]
    ramp = ((torch.arange(w) + 0.5) / w).expand(len(cams), RES, w)
    images = torch.stack([ramp, ramp, ramp, torch.ones_like(ramp)], -1)
    px, _ = cams.project(mesh.vertices)
    samples = plan.sample(images)[..., 0]
    inner = (px[..., 0] > 1) & (px[..., 0] < w - 1)
    assert torch.allclose(samples[inner], (px[..., 0] / w)[inner], atol=1e-5)


def test_disagreement_small_for_exact_and_grows_with_warp(scene):
    _, cams, images, plan = scene
    exact = plan.disagreement(images)
    warped = warp_images(images, warp_fields(np.random.default_rng(0), len(cams), (RES, RES), 3.0, SMOOTH_CYCLES))
    more = plan.disagreement(warped)
    assert 0 <= exact < 0.05
    assert more > 1.5 * exact
    most = plan.disagreement(warp_images(images, warp_fields(np.random.default_rng(0), len(cams), (RES, RES), 6.0,
                                                             SMOOTH_CYCLES)))
    assert most > more


def test_propagation_colours_every_vertex(scene):
    mesh, _, _, _ = scene
    graph = mesh_graph(mesh.faces, mesh.num_vertices)
    known = mesh.vertices[:, 1] > 0.2  # only the top is known
    truth = torch.rand(mesh.num_vertices, 3, generator=torch.Generator().manual_seed(1))
    filled = propagate_colors(truth, known, mesh.faces)
    assert torch.isfinite(filled).all()
    assert torch.equal(filled[known], truth[known])
    # a ring-1 vertex takes the mean of its known neighbours
    coo = graph.tocoo()
    rows, cols = torch.from_numpy(coo.row).long(), torch.from_numpy(coo.col).long()
    ring1 = torch.zeros(mesh.num_vertices, dtype=torch.bool)
    ring1[rows[known[cols]]] = True
    ring1 &= ~known
    v = int(torch.nonzero(ring1)[0])
    nbrs = cols[(rows == v) & known[cols]]
    assert torch.allclose(filled[v], truth[nbrs].mean(0), atol=1e-6)
    # unknown vertices far from the known set still get colours inside the known range
    assert (filled >= truth[known].min(0).values - 1e-6).all()
    assert (filled <= truth[known].max(0).values + 1e-6).all()


def test_propagation_unreached_component_gets_mean():
    tri = torch.tensor([[0, 1, 2], [3, 4, 5]])
    colors = torch.tensor([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [9, 9, 9], [9, 9, 9], [9, 9, 9]])
    known = torch.tensor([True, True, False, False, False, False])
    out = propagate_colors(colors, known, tri)
    assert torch.allclose(out[2], torch.tensor([0.5, 0.5, 0.0]))
    assert torch.allclose(out[3:], torch.tensor([0.5, 0.5, 0.0]).expand(3, 3))


def test_gradient_wrt_images(scene):
    _, _, images, plan = scene
    imgs = images.clone().requires_grad_(True)
    colors = plan.colors(imgs)
    (colors * torch.linspace(0, 1, colors.shape[0])[:, None]).sum().backward()
    g = imgs.grad
    assert torch.isfinite(g).all()
    assert g[..., :3].abs().sum() > 0


def test_mismatched_images_and_cameras(scene):
    mesh, cams, images, plan = scene
    with pytest.raises(InputError, match="5 images but the unprojection plan has 6 cameras"):
        plan.colors(images[:5])
    with pytest.raises(InputError, match="cameras render"):
        plan.colors(images[:, :-1])
    with pytest.raises(InputError, match="view images but"):
        unproject_views(mesh, Views(images[:5], cams))
    with pytest.raises(InputError, match="unknown unprojection parameters"):
        unproject_views(mesh, Views(images, cams), erode=3)


def test_overwrite_mode_keeps_unseen_colours(scene):
    mesh, _, _, _ = scene
    cam = get_convention("instantmesh").input_cameras(0.0, 0.0, res=RES)
    with torch.no_grad():
        image = render_rgba(mesh, cam)
    base = torch.zeros(mesh.num_vertices, 3)
    plan = UnprojectionPlan.build(mesh, cam, mode="overwrite", min_cos=0.0, erode_px=0)
    out = plan.colors(image, base)
    seen = plan.view_weights(image)[0] > 0
    assert seen.any() and (~seen).any()
    assert torch.equal(out[~seen], base[~seen])
    assert torch.allclose(out[seen], plan.sample(image)[0][seen])
    # everything seen faces the camera (cos > 0) and nothing behind it was overwritten
    cos = (cam.view_directions(mesh.vertices)[0] * mesh.vertex_normals()).sum(-1)
    assert (cos[seen] > 0).all()
    assert not seen[mesh.vertices[:, 2] < -0.5].any()
    with pytest.raises(InputError, match="base_colors"):
        plan.colors(image)


def test_unproject_enhancer(scene):
    mesh, cams, images, _ = scene
    state = State(input_image=images[0], mesh=mesh.with_(vertex_colors=torch.zeros_like(mesh.vertices)),
                  convention="instantmesh", views=Views(images, cams))
    out = unproject_enhancer(state, UnprojectConfig(erode_px=ERODE), StageContext())
    assert 0 <= out.artifacts["mv_disagreement"] < 0.05
    assert out.mesh.vertex_colors.shape == (mesh.num_vertices, 3)
    assert out.mesh.vertex_colors.mean() > 0.1  # the zeros were replaced
    bare = State(input_image=images[0], mesh=mesh, convention="instantmesh")
    with pytest.raises(InputError, match="needs multiview images"):
        unproject_enhancer(bare, None, StageContext())


def test_alpha_test_erodes_the_mask(scene):
    mesh, cams, images, base = scene
    # alpha 1 on the left half only: with erosion r, a vertex is foreground only when its
    # whole bilinear footprint lies r pixels inside that half
    w = cams.resolution[1]
    half = images.clone()
    half[..., 3] = 0.0
    half[..., : w // 2, 3] = 1.0
    px, _ = cams.project(mesh.vertices)
    for r in (0, 3):
        plan = UnprojectionPlan.build(mesh, cams, erode_px=r, depth=base.depth)
        fg = plan.foreground(half)
        right_col = torch.floor(px[..., 0] - 0.5) + 1  # right column of the footprint
        assert not fg[right_col > w // 2 - 1 - r].any()
        assert fg[(right_col <= w // 2 - 1 - r) & (px[..., 0] > 1)].all()


def test_unseen_vertices_keep_backbone_colours_or_propagate(scene):
    mesh, cams, images, _ = scene
    base = torch.full_like(mesh.vertices, 0.123)
    state = State(input_image=images[0], mesh=mesh.with_(vertex_colors=base), convention="instantmesh",
                  views=Views(images, cams))
    plan = UnprojectionPlan.build(mesh, cams, erode_px=ERODE)
    unseen = plan.coverage(images) == 0
    assert unseen.any() and (~unseen).any()
    kept = unproject_enhancer(state, UnprojectConfig(erode_px=ERODE, keep_unseen=True), StageContext())
    assert torch.allclose(kept.mesh.vertex_colors[unseen], base[unseen])
    state.mesh = mesh.with_(vertex_colors=base)
    spread = unproject_enhancer(state, UnprojectConfig(erode_px=ERODE, keep_unseen=False), StageContext())
    assert not torch.allclose(spread.mesh.vertex_colors[unseen], base[unseen])
    seen = ~unseen
    assert torch.allclose(kept.mesh.vertex_colors[seen], spread.mesh.vertex_colors[seen], atol=1e-5)
