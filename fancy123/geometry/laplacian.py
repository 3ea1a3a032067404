"""Laplacians for the smoothness term of the Jacobian deformation."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from .jacobians import SparseLinear


def uniform_laplacian(faces: torch.Tensor, num_vertices: int, dtype: torch.dtype = torch.float32) -> SparseLinear:
    """The umbrella Laplacian ``(L X)_i = X_i - mean of i's neighbours`` (V, V) of a mesh (faces
    (F, 3) int) as a :class:`~fancy123.geometry.jacobians.SparseLinear` on ``faces.device``
    (``L @ X`` for (V, C) tensors); rows of isolated vertices are zero."""
    f = faces.detach().cpu().numpy().astype(np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    e = np.concatenate([e, e[:, ::-1]], 0)
    e = e[e[:, 0] != e[:, 1]]
    adj = sp.coo_matrix((np.ones(e.shape[0]), (e[:, 0], e[:, 1])), shape=(num_vertices,) * 2).tocsr()
    adj.data[:] = 1.0  # an edge shared by two faces counts once
    deg = np.asarray(adj.sum(1)).reshape(-1)
    inv = np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)
    lap = sp.diags((deg > 0).astype(np.float64)) - sp.diags(inv) @ adj
    return SparseLinear.from_scipy(lap, dtype, faces.device)


def laplacian_energy(laplacian: SparseLinear, vertices: torch.Tensor) -> torch.Tensor:
    """Mean over vertices of ``||(L X)_i||^2`` (scalar), differentiable w.r.t. ``vertices`` (V, 3)."""
    return (laplacian @ vertices).square().sum(-1).mean()
