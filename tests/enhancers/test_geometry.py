"""The ``geometry`` enhancer on small synthetic shapes: starting from a sphere it converges to a
ground-truth shape given only that shape's normal maps and silhouettes; thin parts and several
components stay finite and unfolded; watertight stays watertight; colours follow the remeshing;
a state without normal maps is refused; the ``mesh`` backbone's normal grid round-trips."""
import numpy as np
import pytest
import torch
import trimesh

from fancy123.backbones.mesh import mesh_backbone
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.enhancers.geometry import GeometryConfig, geometry_enhancer, mesh_quality, refine_geometry
from fancy123.enhancers.geometry.remesh import remesh, transfer_attributes
from fancy123.io.images import merge_grid, save_image
from fancy123.io.mesh import save_mesh
from fancy123.metrics.geometry import chamfer_distance
from fancy123.render import render_alpha, render_normals, render_rgba
from fancy123.state import InputError, Mesh, State, Views

RES = 96
CONV = get_convention("instantmesh")
# Test meshes have about 1k faces, edges ~5x the 50k-face default's: the Laplacian term grows as
# edge^4, so its weight is lowered by about that (1e5 would shrink these meshes).
SMALL = GeometryConfig(rounds=4, steps=20, opt_res=RES, w_laplacian=100.0)


def _mesh(tm: trimesh.Trimesh, color=None) -> Mesh:
    v = torch.as_tensor(np.asarray(tm.vertices), dtype=torch.float32)
    c = None
    if color is not None:
        c = torch.as_tensor(color(np.asarray(tm.vertices)), dtype=torch.float32)
    return Mesh(v, torch.as_tensor(np.asarray(tm.faces), dtype=torch.int64), c)


def _sphere(radius=0.6, sub=3) -> Mesh:
    return _mesh(trimesh.creation.icosphere(subdivisions=sub, radius=radius),
                 color=lambda v: np.clip(0.5 + 0.5 * v, 0, 1))


def _views(target: Mesh, res: int = RES) -> Views:
    """What a backbone would hand over for ``target``: white-background images, alpha and
    world-space normal maps at the convention's MV cameras."""
    cams = CONV.mv_cameras(res=res)
    with torch.no_grad():
        images = render_rgba(target, cams)
        normals = render_normals(target, cams, space="world")
    return Views(images, cams, normals)


def _state(mesh: Mesh, views: Views | None) -> State:
    return State(input_image=torch.zeros(32, 32, 4), mesh=mesh, convention="instantmesh", views=views)


def _outward(mesh: Mesh) -> float:
    """Signed volume (divergence theorem): positive when the faces are wound outward."""
    v = mesh.vertices.double()[mesh.faces]
    return float(torch.linalg.det(v).sum() / 6)


def _box(extents, center=(0, 0, 0)) -> trimesh.Trimesh:
    # a subdivided box, so that the remeshing has something to work with at its own scale
    b = trimesh.creation.box(extents=extents)
    b = b.subdivide().subdivide().subdivide()
    b.apply_translation(center)
    return b


def test_a_sphere_converges_to_the_ground_truth_shape():
    """From a sphere, the normal maps and silhouettes of a squashed capsule move it to the
    capsule: Chamfer distance falls by at least 8x (measured: 18x, 0.296 -> 0.016)."""
    gt = _mesh(trimesh.creation.capsule(height=0.6, radius=0.35, count=[24, 24]))
    gt = gt.with_(vertices=gt.vertices @ torch.tensor([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]]).T * torch.tensor(
        [1.0, 1.0, 0.7]))  # the capsule's axis along Y, squashed in depth: not a sphere in any view
    if _outward(gt) < 0:
        gt = gt.with_(faces=gt.faces.flip(-1))
    start = _sphere()
    before = chamfer_distance(start, gt, n=20000)
    out = refine_geometry(start, _views(gt), SMALL)
    after = chamfer_distance(out.mesh, gt, n=20000)
    assert after < before / 8, (before, after)
    assert out.terms_last["normal"] < 0.3 * out.terms_first["normal"]
    assert out.terms_last["alpha"] < 0.6 * out.terms_first["alpha"]  # the size follows too
    assert out.stopped is None and out.remeshed == SMALL.rounds


def test_thin_parts_and_several_components_stay_finite_and_unfolded():
    """A thin plate beside a sphere (two components), started from a perturbed copy: no NaN,
    no collapsed or folded faces, every component still wound outward."""
    plate = _box((0.9, 0.9, 0.04), center=(0.0, 0.3, 0.0))
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    ball.apply_translation((0.0, -0.55, 0.0))
    gt = _mesh(trimesh.util.concatenate([plate, ball]))
    rng = np.random.default_rng(0)
    start = gt.with_(vertices=gt.vertices * torch.tensor([1.1, 0.9, 1.5]) +
                     torch.as_tensor(rng.normal(0, 0.004, gt.vertices.shape), dtype=torch.float32),
                     vertex_colors=torch.full_like(gt.vertices, 0.5))
    out = refine_geometry(start, _views(gt), GeometryConfig(rounds=2, steps=12, opt_res=RES, w_laplacian=100.0))
    m = out.mesh
    assert torch.isfinite(m.vertices).all() and out.stopped is None
    q = mesh_quality(m.vertices.double().numpy(), m.faces.numpy())
    assert q["collapsed_faces"] == 0 and q["folded_edges"] == 0, q
    parts = trimesh.Trimesh(m.vertices.numpy(), m.faces.numpy(), process=False).split(only_watertight=False)
    assert len(parts) == 2
    assert all(p.volume > 0 for p in parts)
    assert chamfer_distance(m, gt, n=20000) < chamfer_distance(start, gt, n=20000)


def test_watertight_in_watertight_out_and_colours_follow():
    gt = _mesh(trimesh.creation.capsule(height=0.5, radius=0.4, count=[20, 20]))
    start = _sphere(sub=4)
    assert trimesh.Trimesh(start.vertices.numpy(), start.faces.numpy()).is_watertight
    state = geometry_enhancer(_state(start, _views(gt)), GeometryConfig(rounds=2, steps=8, opt_res=64, w_laplacian=100.0),
                              StageContext(progress=False))
    m = state.mesh
    assert trimesh.Trimesh(m.vertices.numpy(), m.faces.numpy(), process=False).is_watertight
    assert m.num_faces != start.num_faces or not torch.equal(m.faces, start.faces)  # it was remeshed
    # faces near the input's count (the target); base colours carried to the new vertices
    assert abs(m.num_faces - start.num_faces) < 0.2 * start.num_faces
    assert state.base_colors.shape == (m.num_vertices, 3)
    assert state.artifacts["geometry_nan_stop"] == 0.0 and state.artifacts["geometry_folded_edges"] == 0.0


def test_colours_transfer_from_the_nearest_surface_point():
    """A colour linear in position survives remeshing to within the interpolation error."""
    src = _sphere(sub=4)
    v, f = src.vertices.double().numpy(), src.faces.numpy()
    v2, f2 = remesh(v, f, 0.05, 3)
    assert f2.shape[0] != f.shape[0]
    lin = np.clip(0.5 + 0.5 * v, 0, 1)
    got = transfer_attributes(v, f, lin, v2)
    assert np.abs(got - np.clip(0.5 + 0.5 * v2, 0, 1)).max() < 0.01


def test_non_manifold_meshes_are_optimised_without_remeshing():
    a = trimesh.creation.icosphere(subdivisions=2, radius=0.4)
    # two spheres sharing one vertex through a duplicated triangle: an edge in three faces
    faces = np.concatenate([a.faces, a.faces[:1]])
    mesh = Mesh(torch.as_tensor(a.vertices, dtype=torch.float32), torch.as_tensor(faces))
    out = refine_geometry(mesh, _views(_sphere()), GeometryConfig(rounds=1, steps=2, opt_res=48))
    assert out.remeshed == 0 and torch.equal(out.mesh.faces, mesh.faces)
    assert torch.isfinite(out.mesh.vertices).all()


def test_a_state_without_normal_maps_is_refused():
    views = _views(_sphere())
    for v in (None, Views(views.images, views.cameras)):
        with pytest.raises(InputError, match="needs MV normal maps") as err:
            geometry_enhancer(_state(_sphere(), v), GeometryConfig(), StageContext(progress=False))
        assert "\n" not in str(err.value)


def test_the_mesh_backbone_reads_a_normal_grid(tmp_path):
    """Camera-space normals written as InstantMesh's grid (rgb = (n + 1) / 2) come back as the
    world-space normal maps (8-bit quantisation: under 1 degree)."""
    gt = _sphere()
    cams = CONV.mv_cameras(res=64)
    with torch.no_grad():
        images = render_rgba(gt, cams)
        cam_n = render_normals(gt, cams, space="camera")
        world_n = render_normals(gt, cams, space="world")
    rows, cols = CONV.grid
    save_image(merge_grid(images[..., :3], rows, cols), tmp_path / "mv.png")
    # background white, as the normal ControlNet's grid: it decodes to length sqrt(3), no normal
    enc = torch.where(cam_n.norm(dim=-1, keepdim=True) > 0.5, (cam_n + 1) / 2, torch.ones_like(cam_n))
    save_image(merge_grid(enc, rows, cols), tmp_path / "mv_normal.png")
    save_image(images[0], tmp_path / "input.png")
    project = gt.with_(vertices=gt.vertices)
    save_mesh(project, tmp_path / "mesh.obj")
    cfg = {"mesh": str(tmp_path / "mesh.obj"), "views": str(tmp_path / "mv.png"), "frame": "project",
           "normals": str(tmp_path / "mv_normal.png"), "input": str(tmp_path / "input.png")}
    state = mesh_backbone(cfg, StageContext(progress=False)).state
    got = state.views.normals
    both = (got.norm(dim=-1) > 0.5) & (world_n.norm(dim=-1) > 0.5)
    assert both.sum() > 0.9 * (world_n.norm(dim=-1) > 0.5).sum()
    cos = (got[both] * world_n[both]).sum(-1).clamp(-1, 1)
    assert float(torch.rad2deg(torch.acos(cos)).mean()) < 1.0
    with pytest.raises(InputError, match="needs backbone.views"):
        mesh_backbone({**cfg, "views": None}, StageContext(progress=False))


def test_the_report_shows_normals_after_a_geometry_stage():
    from fancy123.report import LABEL_H, ROWS, make_report
    from fancy123.state import StageRecord

    mesh = _sphere()
    state = _state(mesh, _views(_sphere(radius=0.5), res=64))
    res = 64
    with_geometry = make_report(state, [StageRecord("backbone", 0.1, mesh), StageRecord("geometry", 0.1, mesh)], res=res)
    without = make_report(state, [StageRecord("backbone", 0.1, mesh)], res=res)
    assert with_geometry.height == LABEL_H + (len(ROWS) + 1) * res
    assert without.height == LABEL_H + len(ROWS) * res
    # the input column's extra tile is the target normal map: coloured, not blank
    tile = np.asarray(with_geometry)[LABEL_H + len(ROWS) * res:, :res]
    assert (np.abs(tile.astype(int) - 255).sum(-1) > 30).mean() > 0.1


def test_repeated_calls_give_the_same_mesh():
    """The same input gives the same output, call after call in one process (each round holds its
    own Cholesky factor; with largesteps' id-keyed solver cache a 50k-face mesh's second call
    differed from its first at 1e-8 after five steps; this small mesh did not show it)."""
    views = _views(_mesh(trimesh.creation.capsule(height=0.5, radius=0.4, count=[16, 16])), res=48)
    cfg = GeometryConfig(rounds=2, steps=3, opt_res=48, w_laplacian=100.0)
    first, second = (refine_geometry(_sphere(sub=2), views, cfg) for _ in range(2))
    assert first.losses == second.losses
    assert torch.equal(first.mesh.vertices, second.mesh.vertices) and torch.equal(first.mesh.faces, second.mesh.faces)
