"""Laplacians for the smoothness term of the Jacobian deformation."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch


def uniform_laplacian(faces: torch.Tensor, num_vertices: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """The umbrella Laplacian ``(L V)_i = V_i - mean of i's neighbours`` as a torch sparse COO
    (V, V) on ``faces.device``; rows of isolated vertices are zero. faces: (F, 3) int."""
    f = faces.detach().cpu().numpy().astype(np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    e = np.concatenate([e, e[:, ::-1]], 0)
    adj = sp.coo_matrix((np.ones(e.shape[0]), (e[:, 0], e[:, 1])), shape=(num_vertices,) * 2).tocsr()
    adj.data[:] = 1.0  # an edge shared by two faces counts once
    deg = np.asarray(adj.sum(1)).reshape(-1)
    inv = np.where(deg > 0, 1.0 / np.maximum(deg, 1), 0.0)
    lap = (sp.diags((deg > 0).astype(np.float64)) - sp.diags(inv) @ adj).tocoo()
    idx = torch.from_numpy(np.stack([lap.row, lap.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(lap.data), size=lap.shape, dtype=dtype, check_invariants=False,
                                   device=faces.device).coalesce()


def laplacian_energy(laplacian: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """Mean over vertices of ``||(L V)_i||^2`` (scalar), differentiable w.r.t. ``vertices`` (V, 3)."""
    lv = laplacian @ vertices.to(laplacian.dtype)
    return lv.square().sum(-1).mean()
