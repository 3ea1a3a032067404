"""Per-face Jacobians of a triangle mesh: ``J = grad V`` with libigl's intrinsic gradient.

For face ``f`` and vertex positions ``V`` (V, 3), ``J[f]`` is the (3, 3) matrix
``J[f, c, d] = dV_c / dx_d``: the gradient, in the rest face's plane, of the c-th coordinate of
the (piecewise linear) deformed positions, so ``J[f] @ t`` maps a rest tangent vector ``t`` of
the face to the deformed one. At the rest positions ``J0 = grad V0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import warnings

import igl
import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse import csgraph


def connected_components(faces: np.ndarray, num_vertices: int) -> np.ndarray:
    """(V,) int64 component label of each vertex, by shared faces; a vertex in no face is a
    component of its own. faces: (F, 3) int."""
    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    adj = sp.coo_matrix((np.ones(rows.shape[0], dtype=np.int8), (rows, cols)), shape=(num_vertices,) * 2)
    _, labels = csgraph.connected_components(adj.tocsr(), directed=False)
    return labels.astype(np.int64)


class _SparseLinear(torch.autograd.Function):
    """y = M x for a fixed sparse M; backward g -> M^T g with the precomputed transpose (torch's
    own backward of a sparse matmul transposes M every call)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, mat: torch.Tensor, mat_t: torch.Tensor) -> torch.Tensor:
        ctx.mat_t = mat_t
        return mat @ x

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return ctx.mat_t @ grad, None, None


@dataclass
class SparseLinear:
    """A fixed sparse matrix (torch CSR, CPU or CUDA) and its transpose; ``op @ x`` is differentiable
    w.r.t. the dense x (rows, C)."""

    mat: torch.Tensor
    mat_t: torch.Tensor

    @classmethod
    def from_scipy(cls, m: sp.spmatrix, dtype: torch.dtype = torch.float64, device=None) -> "SparseLinear":
        return cls(_csr(m, dtype, device), _csr(m.T, dtype, device))

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.mat.shape)

    def __matmul__(self, x: torch.Tensor) -> torch.Tensor:
        return _SparseLinear.apply(x.to(self.mat.dtype), self.mat, self.mat_t)


def _csr(m: sp.spmatrix, dtype: torch.dtype, device) -> torch.Tensor:
    c = sp.csr_matrix(m)
    c.sort_indices()
    with warnings.catch_warnings():  # "sparse CSR support is in beta": the matmul used here is stable
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(torch.from_numpy(c.indptr.astype(np.int64)),
                                       torch.from_numpy(c.indices.astype(np.int64)),
                                       torch.from_numpy(c.data.astype(np.float64)), size=c.shape, dtype=dtype,
                                       device=device, check_invariants=False)


@dataclass
class JacobianOperator:
    """The gradient operator of one rest mesh and what the Poisson system needs from it.

    Attributes (V vertices, F faces):
        grad: scipy (3F, V) libigl ``grad`` (rows: all d/dx, then all d/dy, then all d/dz).
        areas: (F,) float64 numpy face areas (libigl ``doublearea`` / 2), floored at a tiny
            positive value so degenerate faces weigh nothing but keep the system well posed.
        degenerate: (F,) bool numpy: faces of (near) zero area, whose gradient libigl leaves
            non-finite; their rows of ``grad`` are zero (a zero Jacobian, no influence).
        grad_op: ``G`` (3F, V) and div_op: ``G^T A`` (V, 3F) as :class:`SparseLinear` (float64).
    """

    grad: sp.csr_matrix
    areas: np.ndarray
    degenerate: np.ndarray
    grad_op: SparseLinear
    div_op: SparseLinear
    num_vertices: int
    num_faces: int

    @classmethod
    def build(cls, vertices: torch.Tensor, faces: torch.Tensor,
              dtype: torch.dtype = torch.float64) -> "JacobianOperator":
        """vertices (V, 3), faces (F, 3) int of the rest mesh; operators on ``vertices.device``."""
        v = vertices.detach().double().cpu().numpy()
        f = faces.detach().cpu().numpy().astype(np.int64)
        grad = sp.csr_matrix(igl.grad(v, f))
        area = igl.doublearea(v, f).reshape(-1) / 2
        floor = max(float(area.mean()), 1e-30) * 1e-10
        # zero-area faces (collinear or coincident corners: common in remeshed and scanned meshes)
        # get non-finite gradient rows from libigl; they carry no surface, so they get none
        row_of_entry = np.repeat(np.arange(grad.shape[0]), np.diff(grad.indptr))
        bad_rows = np.zeros(grad.shape[0], dtype=bool)
        bad_rows[row_of_entry[~np.isfinite(grad.data)]] = True
        degenerate = (area <= floor) | bad_rows.reshape(3, -1).any(0)
        if degenerate.any():
            grad.data[np.tile(degenerate, 3)[row_of_entry]] = 0.0
            grad.eliminate_zeros()
        area = np.maximum(area, floor)
        dev = vertices.device
        div = (grad.T @ sp.diags(np.tile(area, 3))).tocsr()
        return cls(grad, area, degenerate, SparseLinear.from_scipy(grad, dtype, dev),
                   SparseLinear.from_scipy(div, dtype, dev), int(v.shape[0]), int(f.shape[0]))

    def jacobians(self, vertices: torch.Tensor) -> torch.Tensor:
        """Per-face Jacobians (F, 3, 3) ``J[f, c, d] = dV_c/dx_d`` of positions (V, 3);
        differentiable w.r.t. ``vertices``; float64."""
        g = self.grad_op @ vertices  # (3F, 3): row d*F + f, column c
        return g.reshape(3, self.num_faces, 3).permute(1, 2, 0)

    def divergence(self, jacobians: torch.Tensor) -> torch.Tensor:
        """The Poisson right-hand side ``G^T A J`` (V, 3) float64 of Jacobians (F, 3, 3); differentiable."""
        stacked = jacobians.permute(2, 0, 1).reshape(3 * self.num_faces, 3)
        return self.div_op @ stacked
