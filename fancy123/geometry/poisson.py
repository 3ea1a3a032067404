"""Vertex positions from per-face Jacobians: the Poisson solve of SPEC section 4.

``V'`` minimises ``sum_f A_f ||grad V'|_f - J_f||^2``, i.e. solves ``L V' = G^T A J`` with
``L = G^T A G``. ``L`` is singular by one translation per connected component, so one vertex
per component is pinned (its row and column dropped) and, after the solve, each component is
translated so that its vertex centroid is the rest mesh's. ``L`` (reduced) is factorised once
per mesh with cholespy (CPU or CUDA); the backward of the solve is a solve with the same factor
(``L`` is symmetric), so gradients flow from the positions to the Jacobians. Everything runs in
float64: the Jacobian-to-position map loses digits in float32 on meshes of 10^5 vertices.

Faces of zero area have no gradient (``JacobianOperator.degenerate``). Their vertices are also
held, with a weight ``DEGENERATE_WEIGHT`` of the system's mean diagonal, to move as their
neighbours do (:func:`_hold_degenerate`): a vertex that lies on degenerate faces only would
otherwise be unconstrained (a singular system). ``solve(rest_jacobians)`` still gives back the
rest mesh.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from .jacobians import JacobianOperator, connected_components

log = logging.getLogger(__name__)
DEGENERATE_WEIGHT = 1e-4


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
    """

    op: JacobianOperator
    labels: torch.Tensor
    free: torch.Tensor
    centroids: torch.Tensor
    counts: torch.Tensor
    rest_jacobians: torch.Tensor
    num_vertices: int
    _solver: object = None
    rest_rhs: torch.Tensor | None = None  # (V, 3) float64 constant right-hand side of the degenerate term

    @classmethod
    def build(cls, vertices: torch.Tensor, faces: torch.Tensor) -> "PoissonSolver":
        """Factorise the system of the rest mesh ``vertices`` (V, 3), ``faces`` (F, 3) int."""
        from cholespy import CholeskySolverD, MatrixType

        dev = vertices.device
        nv = int(vertices.shape[0])
        op = JacobianOperator.build(vertices, faces)
        lap = (op.grad.T @ sp.diags(np.tile(op.areas, 3)) @ op.grad).tocsr()
        rest_rhs = None
        if op.degenerate.any():
            lap, rest_rhs = _hold_degenerate(lap, vertices, faces, op.degenerate)
        labels = connected_components(faces.detach().cpu().numpy(), nv)
        ncomp = int(labels.max()) + 1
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
            solver = CholeskySolverD(int(free.size), t(reduced.row, torch.int32), t(reduced.col, torch.int32),
                                     t(reduced.data, torch.float64), MatrixType.COO)
        log.debug("poisson: %d vertices, %d faces, %d components", nv, op.num_faces, ncomp)
        if rest_rhs is not None:
            log.debug("poisson: %d degenerate faces held by the umbrella term", int(op.degenerate.sum()))
            rest_rhs = torch.from_numpy(rest_rhs).to(dev)
        return cls(op, lab_t, torch.from_numpy(free).to(dev), centroids, counts, op.jacobians(v64), nv, solver,
                   rest_rhs)

    @property
    def num_components(self) -> int:
        return int(self.centroids.shape[0])

    def solve(self, jacobians: torch.Tensor) -> torch.Tensor:
        """Vertex positions (V, 3) float64 from per-face Jacobians (F, 3, 3) (any float dtype);
        differentiable w.r.t. ``jacobians``. ``solve(rest_jacobians)`` gives back the rest mesh."""
        rhs = self.op.divergence(jacobians)  # (V, 3) float64
        if self.rest_rhs is not None:
            rhs = rhs + self.rest_rhs
        out = torch.zeros(self.num_vertices, 3, dtype=torch.float64, device=rhs.device)
        if self._solver is not None:
            x = _CholeskySolve.apply(rhs[self.free], self._solver)
            out = out.index_put((self.free,), x)
        # restore each component's rest centroid (the pinned vertices sit at 0 before this)
        ncomp = self.num_components
        mean = torch.zeros(ncomp, 3, dtype=out.dtype, device=out.device).index_add(0, self.labels, out)
        shift = self.centroids - mean / self.counts[:, None]
        return out + shift[self.labels]


def _hold_degenerate(lap: sp.csr_matrix, vertices: torch.Tensor, faces: torch.Tensor, degenerate: np.ndarray
                     ) -> tuple[sp.csr_matrix, np.ndarray]:
    """``lap + w P^T P`` and ``w P^T P V0`` (V, 3): the least-squares term ``w ||P (V - V0)||^2``
    on the offset of each vertex of a degenerate face from the inverse-distance-weighted mean of its
    neighbours' offsets (``P = I - W``, rows summing to zero: translation invariant, so the pinning
    still applies, and zero at the rest mesh). A vertex coincident with a neighbour moves with it, an
    edge's midpoint with the edge. ``w`` is ``DEGENERATE_WEIGHT`` times the mean diagonal of ``lap``."""
    v0 = vertices.detach().double().cpu().numpy()
    f = faces.detach().cpu().numpy().astype(np.int64)
    nv = v0.shape[0]
    held = np.unique(f[degenerate])
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    adj = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(nv, nv))[held].tocoo()
    i, j = held[adj.row], adj.col
    keep = i != j
    i, j, r = i[keep], j[keep], adj.row[keep]
    extent = float(np.ptp(v0, axis=0).max()) if nv else 1.0
    inv = 1.0 / (np.linalg.norm(v0[i] - v0[j], axis=1) + 1e-9 * max(extent, 1e-30))
    total = np.bincount(r, weights=inv, minlength=held.size)
    weights = sp.csr_matrix((inv / total[r], (r, j)), shape=(held.size, nv))
    p = (sp.csr_matrix((np.ones(held.size), (np.arange(held.size), held)), shape=(held.size, nv)) - weights).tocsr()
    diag = lap.diagonal()
    w = DEGENERATE_WEIGHT * float(diag[diag > 0].mean() if (diag > 0).any() else 1.0)
    ptp = (p.T @ p).tocsr()
    return (lap + w * ptp).tocsr(), w * (ptp @ v0)
