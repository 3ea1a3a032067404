"""Per-face Jacobians of a triangle mesh: ``J = grad V`` with libigl's intrinsic gradient.

For face ``f`` and vertex positions ``V`` (V, 3), ``J[f]`` is the (3, 3) matrix
``J[f, c, d] = dV_c / dx_d``: the gradient, in the rest face's plane, of the c-th coordinate of
the (piecewise linear) deformed positions, so ``J[f] @ t`` maps a rest tangent vector ``t`` of
the face to the deformed one. At the rest positions ``J0 = grad V0``.
"""
from __future__ import annotations

from dataclasses import dataclass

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


def _torch_sparse(m: sp.spmatrix, dtype: torch.dtype, device) -> torch.Tensor:
    """A scipy sparse matrix as a coalesced torch sparse COO tensor (matmul with a dense tensor,
    differentiable w.r.t. it, on CPU and CUDA)."""
    c = m.tocoo()
    idx = torch.from_numpy(np.stack([c.row, c.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(c.data.astype(np.float64)), size=c.shape, check_invariants=False,
                                   dtype=dtype, device=device).coalesce()


@dataclass
class JacobianOperator:
    """The gradient operator of one rest mesh and what the Poisson system needs from it.

    Attributes (V vertices, F faces):
        grad: scipy (3F, V) libigl ``grad`` (rows: all d/dx, then all d/dy, then all d/dz).
        areas: (F,) float64 face areas (libigl ``doublearea`` / 2), floored at a tiny positive
            value so degenerate faces weigh nothing but keep the system well posed.
        grad_t: torch sparse (3F, V) of ``grad``; div_t: torch sparse (V, 3F) ``G^T A``.
    """

    grad: sp.csr_matrix
    areas: np.ndarray
    grad_t: torch.Tensor
    div_t: torch.Tensor
    num_faces: int

    @classmethod
    def build(cls, vertices: torch.Tensor, faces: torch.Tensor, dtype: torch.dtype = torch.float64) -> "JacobianOperator":
        """vertices (V, 3), faces (F, 3) int of the rest mesh; operators on ``vertices.device``."""
        v = vertices.detach().double().cpu().numpy()
        f = faces.detach().cpu().numpy().astype(np.int64)
        grad = sp.csr_matrix(igl.grad(v, f))
        area = igl.doublearea(v, f).reshape(-1) / 2
        floor = max(float(area.mean()), 1e-30) * 1e-10
        area = np.maximum(area, floor)
        weights = sp.diags(np.tile(area, 3))
        dev = vertices.device
        return cls(grad, area, _torch_sparse(grad, dtype, dev), _torch_sparse(grad.T @ weights, dtype, dev),
                   int(f.shape[0]))

    def jacobians(self, vertices: torch.Tensor) -> torch.Tensor:
        """Per-face Jacobians (F, 3, 3) ``J[f, c, d] = dV_c/dx_d`` of positions (V, 3);
        differentiable w.r.t. ``vertices``; in the operator's dtype."""
        g = self.grad_t @ vertices.to(self.grad_t.dtype)  # (3F, 3): row d*F + f, column c
        return g.reshape(3, self.num_faces, 3).permute(1, 2, 0)

    def divergence(self, jacobians: torch.Tensor) -> torch.Tensor:
        """The Poisson right-hand side ``G^T A J`` (V, 3) of Jacobians (F, 3, 3)."""
        stacked = jacobians.to(self.div_t.dtype).permute(2, 0, 1).reshape(3 * self.num_faces, 3)
        return self.div_t @ stacked
