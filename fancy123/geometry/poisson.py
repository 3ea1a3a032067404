"""Vertex positions from per-face Jacobians: the Poisson solve of SPEC section 4.

``V'`` minimises ``sum_f A_f ||grad V'|_f - J_f||^2``, i.e. solves ``L V' = G^T A J`` with
``L = G^T A G``. ``L`` is singular by one translation per connected component, so one vertex
per component is pinned (its row and column dropped) and, after the solve, each component is
translated so that its vertex centroid is the rest mesh's. ``L`` (reduced) is factorised once
per mesh with cholespy (CPU or CUDA); the backward of the solve is a solve with the same factor
(``L`` is symmetric), so gradients flow from the positions to the Jacobians. Everything runs in
float64: the Jacobian-to-position map loses digits in float32 on meshes of 10^5 vertices.

Faces of zero area carry no surface and get no gradient (``JacobianOperator.degenerate``); the
components are those of the other faces. A vertex on degenerate faces only (a "loose" vertex, in
no face with area) is left out of the system, which it would make singular, and moves with its
neighbours: by the inverse-distance mean of their displacements, or the nearest vertex's where
all its neighbours are loose too (:func:`_follow_matrix`). ``solve(rest_jacobians)`` still gives
back the rest mesh.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from .jacobians import JacobianOperator, SparseLinear, connected_components

log = logging.getLogger(__name__)


class PoissonError(ValueError):
    """The Poisson system of a mesh could not be factorised (the message says why and what to do)."""


class _CholeskySolve(torch.autograd.Function):
    """x = L^-1 b with a prefactorised symmetric L; backward: grad_b = L^-1 grad_x."""

    @staticmethod
    def forward(ctx, b: torch.Tensor, solver) -> torch.Tensor:
        ctx.solver = solver
        return _solve(solver, b)

    @staticmethod
    def backward(ctx, grad_x: torch.Tensor):
        return _solve(ctx.solver, grad_x), None


def _solve(solver, b: torch.Tensor) -> torch.Tensor:
    b = b.detach().contiguous()
    x = torch.empty_like(b)
    solver.solve(b, x)
    return x


@dataclass
class PoissonSolver:
    """The prefactorised Poisson system of one rest mesh.

    Attributes (V vertices, C components):
        op: the mesh's :class:`~fancy123.geometry.jacobians.JacobianOperator`.
        labels: (V,) int64 component of each vertex (torch, on the mesh's device).
        free: (V - C,) int64 ids of the unpinned vertices (rows kept in the system).
        centroids: (C, 3) float64 rest centroid of each component.
        counts: (C,) float64 vertices per component.
        rest_jacobians: (F, 3, 3) float64 ``J0 = grad V0``.
        loose: (L,) int64 ids of the vertices on degenerate faces only, or None; follow: their
            (L, V) weights over the other vertices' displacements; rest: (V, 3) float64 ``V0``.
    """

    op: JacobianOperator
    labels: torch.Tensor
    free: torch.Tensor
    centroids: torch.Tensor
    counts: torch.Tensor
    rest_jacobians: torch.Tensor
    num_vertices: int
    _solver: object = None
    loose: torch.Tensor | None = None
    follow: SparseLinear | None = None
    rest: torch.Tensor | None = None

    @classmethod
    def build(cls, vertices: torch.Tensor, faces: torch.Tensor) -> "PoissonSolver":
        """Factorise the system of the rest mesh ``vertices`` (V, 3), ``faces`` (F, 3) int."""
        from cholespy import CholeskySolverD, MatrixType

        dev = vertices.device
        nv = int(vertices.shape[0])
        op = JacobianOperator.build(vertices, faces)
        lap = (op.grad.T @ sp.diags(np.tile(op.areas, 3)) @ op.grad).tocsr()
        f = faces.detach().cpu().numpy().astype(np.int64)
        good = ~op.degenerate
        labels = connected_components(f[good], nv)  # a loose vertex is a component of its own
        ncomp = int(labels.max()) + 1
        loose = follow = None
        if op.degenerate.any():
            on_good = np.zeros(nv, dtype=bool)
            on_good[f[good].ravel()] = True
            is_loose = np.zeros(nv, dtype=bool)
            is_loose[f[op.degenerate].ravel()] = True
            is_loose &= ~on_good
            if is_loose.any() and on_good.any():
                loose = np.nonzero(is_loose)[0]
                follow = SparseLinear.from_scipy(_follow_matrix(vertices, f, loose, on_good), device=dev)
            log.debug("poisson: %d degenerate faces, %d vertices on them only", int(op.degenerate.sum()),
                      int(is_loose.sum()))
        # pin the first vertex of each component
        _, first = np.unique(labels, return_index=True)
        keep = np.ones(nv, dtype=bool)
        keep[first] = False
        free = np.nonzero(keep)[0]
        reduced = lap[free][:, free].tocoo()
        v64 = vertices.detach().double()
        lab_t = torch.from_numpy(labels).to(dev)
        counts = torch.bincount(lab_t, minlength=ncomp).double()
        centroids = torch.zeros(ncomp, 3, dtype=torch.float64, device=dev).index_add_(0, lab_t, v64) / counts[:, None]
        solver = None
        if free.size:
            def t(a, dtype):
                return torch.from_numpy(np.ascontiguousarray(a)).to(device=dev, dtype=dtype)
            try:
                solver = CholeskySolverD(int(free.size), t(reduced.row, torch.int32), t(reduced.col, torch.int32),
                                         t(reduced.data, torch.float64), MatrixType.COO)
            except ValueError as exc:  # cholespy: "Matrix is not positive definite!"
                raise PoissonError(f"the Poisson system of this mesh ({nv} vertices, {op.num_faces} faces, "
                                   f"{int(op.degenerate.sum())} of zero area) cannot be factorised ({exc}); "
                                   "near-degenerate faces are the usual cause: clean the mesh (e.g. "
                                   "trimesh's process=True, or pymeshlab's duplicate-vertex and "
                                   "null-face removal)") from exc
        log.debug("poisson: %d vertices, %d faces, %d components", nv, op.num_faces, ncomp)
        return cls(op, lab_t, torch.from_numpy(free).to(dev), centroids, counts, op.jacobians(v64), nv, solver,
                   None if loose is None else torch.from_numpy(loose).to(dev), follow,
                   None if loose is None else v64.clone())

    @property
    def num_components(self) -> int:
        return int(self.centroids.shape[0])

    def solve(self, jacobians: torch.Tensor) -> torch.Tensor:
        """Vertex positions (V, 3) float64 from per-face Jacobians (F, 3, 3) (any float dtype);
        differentiable w.r.t. ``jacobians``. ``solve(rest_jacobians)`` gives back the rest mesh."""
        rhs = self.op.divergence(jacobians)  # (V, 3) float64
        out = torch.zeros(self.num_vertices, 3, dtype=torch.float64, device=rhs.device)
        if self._solver is not None:
            x = _CholeskySolve.apply(rhs[self.free], self._solver)
            out = out.index_put((self.free,), x)
        # restore each component's rest centroid (the pinned vertices sit at 0 before this)
        ncomp = self.num_components
        mean = torch.zeros(ncomp, 3, dtype=out.dtype, device=out.device).index_add(0, self.labels, out)
        shift = self.centroids - mean / self.counts[:, None]
        out = out + shift[self.labels]
        if self.loose is not None:  # loose vertices take their neighbours' displacement
            out = out.index_put((self.loose,), self.rest[self.loose] + self.follow @ (out - self.rest))
        return out


def _follow_matrix(vertices: torch.Tensor, faces: np.ndarray, loose: np.ndarray, on_good: np.ndarray
                   ) -> sp.csr_matrix:
    """(L, V) weights of each loose vertex over the displacements of non-loose vertices: the
    inverse-distance weights of its mesh neighbours that lie on a face with area (a coincident
    twin dominates, an edge's midpoint takes the mean of the two ends), or 1 on the nearest such
    vertex where it has none. vertices (V, 3); faces (F, 3) int64; loose (L,) ids; on_good (V,) bool."""
    import igl
    from scipy.spatial import cKDTree

    v = vertices.detach().double().cpu().numpy()
    nv = v.shape[0]
    adj = sp.csr_matrix(igl.adjacency_matrix(faces), shape=(nv, nv))[loose].tocoo()  # each neighbour once
    sel = on_good[adj.col]
    r, c = adj.row[sel], adj.col[sel]
    eps = 1e-6 * max(float(np.ptp(v, axis=0).max()), 1e-30)
    w = 1.0 / (np.linalg.norm(v[loose[r]] - v[c], axis=1) + eps)
    lonely = np.setdiff1d(np.arange(loose.size), r)
    if lonely.size:
        good_ids = np.nonzero(on_good)[0]
        _, k = cKDTree(v[good_ids]).query(v[loose[lonely]])
        r = np.concatenate([r, lonely])
        c = np.concatenate([c, good_ids[k]])
        w = np.concatenate([w, np.ones(lonely.size)])
    total = np.bincount(r, weights=w, minlength=loose.size)
    return sp.csr_matrix((w / total[r], (r, c)), shape=(loose.size, nv))
