"""Barycentric interpolation in plain torch (the reference; ``cpu/interpolate.py`` is the CPU
fast path)."""
from __future__ import annotations

import torch


def interpolate_fg(table: torch.Tensor, vidx: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
    """Attributes at the foreground pixels: table (M, C), vidx (P, 3) int64 rows of each
    pixel's triangle corners, bary (P, 3) -> (P, C) ``sum_j bary[p, j] table[vidx[p, j]]``,
    in table's dtype; differentiable w.r.t. table and bary."""
    bary = bary.to(table.dtype)
    corners = table[vidx.reshape(-1)].view(-1, 3, table.shape[-1])  # (P, 3, C)
    return torch.einsum("pkc,pk->pc", corners, bary)


def barycentric_mix(table: torch.Tensor, vidx: torch.Tensor, bary: torch.Tensor) -> torch.Tensor:
    """``sum_j bary[p, j] * table[vidx[p, j]]``: table (M, C), vidx (P, 3) int64, bary (P, 3)
    -> (P, C), differentiable w.r.t. table and bary (a gather and a weighted sum)."""
    return (table.index_select(0, vidx.reshape(-1)).view(*vidx.shape, -1) * bary[..., None]).sum(1)
