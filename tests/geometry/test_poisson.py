"""The Poisson solve of the Jacobian deformation: exact reconstruction, gradients, many components."""
import numpy as np
import pytest
import torch

from fancy123.geometry import PoissonSolver, connected_components, laplacian_energy, uniform_laplacian
from fancy123.io.mesh import load_gso_object


def _icosphere_like(n_rings=6, n_seg=8, offset=(0.0, 0.0, 0.0), scale=1.0):
    """A closed UV sphere (V, 3) float64, (F, 3) int64, shifted by ``offset``."""
    verts = [(0.0, 1.0, 0.0)]
    for i in range(1, n_rings):
        th = np.pi * i / n_rings
        for j in range(n_seg):
            ph = 2 * np.pi * j / n_seg
            verts.append((np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)))
    verts.append((0.0, -1.0, 0.0))
    faces = []
    for j in range(n_seg):
        faces.append((0, 1 + (j + 1) % n_seg, 1 + j))
    for i in range(n_rings - 2):
        a, b = 1 + i * n_seg, 1 + (i + 1) * n_seg
        for j in range(n_seg):
            j1 = (j + 1) % n_seg
            faces += [(a + j, a + j1, b + j), (a + j1, b + j1, b + j)]
    last = len(verts) - 1
    base = 1 + (n_rings - 2) * n_seg
    for j in range(n_seg):
        faces.append((last, base + j, base + (j + 1) % n_seg))
    v = np.asarray(verts) * scale + np.asarray(offset)
    return torch.from_numpy(v), torch.tensor(faces, dtype=torch.int64)


def _many(count, rng):
    vs, fs, n = [], [], 0
    for k in range(count):
        v, f = _icosphere_like(offset=rng.uniform(-3, 3, 3), scale=rng.uniform(0.2, 0.6))
        vs.append(v)
        fs.append(f + n)
        n += v.shape[0]
    return torch.cat(vs), torch.cat(fs)


@pytest.mark.parametrize("name", ["Cole_Hardware_Mug_Classic_Blue", None])
def test_solve_reproduces_multi_component_scan(name, gso_root, example_object):
    folder = gso_root / name if name else example_object
    mesh = load_gso_object(folder)
    solver = PoissonSolver.build(mesh.vertices, mesh.faces)
    if name:
        assert solver.num_components == 2
    assert solver.num_components >= 1
    v = solver.solve(solver.rest_jacobians)
    extent = float((mesh.vertices.max(0).values - mesh.vertices.min(0).values).max())
    # the GSO OBJ stores float32 positions: the float64 round trip is exact to ~1e-12 of the extent
    assert float((v - mesh.vertices.double()).abs().max()) < 1e-9 * extent
    # and from float32 Jacobians to float32 tolerance
    v32 = solver.solve(solver.rest_jacobians.float())
    assert float((v32 - mesh.vertices.double()).abs().max()) < 1e-5 * extent


def test_gradient_matches_finite_differences():
    v, f = _many(2, np.random.default_rng(0))
    solver = PoissonSolver.build(v, f)
    gen = torch.Generator().manual_seed(0)
    jac = (solver.rest_jacobians + 0.1 * torch.randn(solver.rest_jacobians.shape, generator=gen,
                                                     dtype=torch.float64)).requires_grad_()
    weights = torch.randn(v.shape, generator=gen, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda j: (solver.solve(j) * weights).sum(), (jac,), eps=1e-6, atol=1e-7)
    # through the Laplacian energy as well (the deformation's smoothness term)
    lap = uniform_laplacian(f, v.shape[0], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda j: laplacian_energy(lap, solver.solve(j)), (jac,), eps=1e-6, atol=1e-7)


def test_thirty_components_deform():
    rng = np.random.default_rng(1)
    v, f = _many(30, rng)
    v = torch.cat([v, torch.tensor([[9.0, 9.0, 9.0]], dtype=torch.float64)])  # an isolated vertex too
    labels = connected_components(f.numpy(), v.shape[0])
    assert labels.max() + 1 == 31
    solver = PoissonSolver.build(v, f)
    assert solver.num_components == 31
    assert float((solver.solve(solver.rest_jacobians) - v).abs().max()) < 1e-10
    # a stretch along x of every face's Jacobian: each component stretches about its own centroid
    stretch = torch.diag(torch.tensor([1.5, 1.0, 1.0], dtype=torch.float64))
    out = solver.solve(stretch @ solver.rest_jacobians)
    assert torch.isfinite(out).all()
    lab = torch.from_numpy(labels)
    for c in (0, 17, 29):
        sel = lab == c
        rest, moved = v[sel], out[sel]
        assert torch.allclose(moved.mean(0), rest.mean(0), atol=1e-10)
        want = (rest - rest.mean(0)) @ stretch.T + rest.mean(0)
        assert float((moved - want).abs().max()) < 1e-8
    assert torch.allclose(out[-1], v[-1])  # the isolated vertex stays


def test_laplacian_is_zero_on_flat_grid_interior():
    n = 6
    xs, ys = np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64))
    v = torch.from_numpy(np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], -1))
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            faces += [(a, a + 1, a + n), (a + 1, a + n + 1, a + n)]
    f = torch.tensor(faces)
    lap = uniform_laplacian(f, n * n, dtype=torch.float64)
    lv = lap @ v
    interior = [i * n + j for i in range(1, n - 1) for j in range(1, n - 1)]
    assert float(lv[interior].abs().max()) < 1e-12
    bumped = v.clone()
    bumped[interior[0], 2] = 1.0
    assert float(laplacian_energy(lap, bumped)) > 0


def _with_degenerate_faces():
    """A sphere plus two zero-area faces: one on a new vertex coincident with vertex 5 (that vertex
    lies on no other face), one on a new vertex at the midpoint of an edge (collinear corners)."""
    v, f = _icosphere_like()
    a, b = int(f[0, 0]), int(f[0, 1])
    extra = torch.stack([v[5], (v[a] + v[b]) / 2])
    n = v.shape[0]
    faces = torch.cat([f, torch.tensor([[5, n, int(f[7, 1])], [a, n + 1, b]])])
    return torch.cat([v, extra]), faces, n


def test_degenerate_faces_solve_finite_and_follow_their_neighbours():
    v, f, n = _with_degenerate_faces()
    solver = PoissonSolver.build(v, f)
    assert solver.op.degenerate.sum() == 2 and solver.op.degenerate[-2:].all()
    assert solver.loose.tolist() == [n, n + 1]  # on degenerate faces only
    assert torch.isfinite(solver.rest_jacobians).all()
    assert float((solver.solve(solver.rest_jacobians) - v).abs().max()) < 1e-9
    stretch = torch.diag(torch.tensor([1.5, 1.0, 1.0], dtype=torch.float64))
    jac = (stretch @ solver.rest_jacobians).requires_grad_()
    out = solver.solve(jac)
    out.square().sum().backward()
    out = out.detach()
    assert torch.isfinite(out).all() and torch.isfinite(jac.grad).all()
    # the surface stretches exactly as without the extra faces, and the extra vertices go with it
    plain = PoissonSolver.build(v[:n], f[:-2])
    assert float((out[:n] - plain.solve(stretch @ plain.rest_jacobians)).abs().max()) < 1e-9
    assert float((out[n] - out[5]).norm()) < 1e-5  # the coincident vertex stays on vertex 5
    a, b = int(f[0, 0]), int(f[0, 1])
    assert float((out[n + 1] - (out[a] + out[b]) / 2).norm()) < 1e-9  # the midpoint stays the midpoint


def test_unfactorisable_system_stops_fidelity_cleanly(monkeypatch, example_object):
    """A system cholespy cannot factorise (near-degenerate faces) is a clear error, and the
    fidelity loop turns it into a stop that keeps the mesh as it was."""
    from fancy123.enhancers.fidelity import FidelityConfig, deform_to_input
    from fancy123.geometry import PoissonError, poisson

    class Refusing:
        def __init__(self, *args):
            raise ValueError("Matrix is not positive definite!")

    import cholespy
    monkeypatch.setattr(cholespy, "CholeskySolverD", Refusing)
    v, f = _icosphere_like()
    with pytest.raises(PoissonError, match="cannot be factorised.*clean the mesh"):
        poisson.PoissonSolver.build(v, f)
    mesh = load_gso_object(example_object)
    image = torch.ones(64, 64, 4)
    from fancy123.cameras import Cameras
    cam = Cameras.from_orbit([0.0], [0.0], 4.0, 64, fov_y_deg=30.0)
    result = deform_to_input(mesh, image, cam, FidelityConfig(iterations=5, opt_res=64))
    assert "cannot be factorised" in result.stopped
    assert torch.equal(result.vertices, mesh.vertices)
