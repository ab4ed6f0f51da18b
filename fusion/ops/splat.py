"""Pooling of lifted camera features into BEV cells by ``index_add_`` (replaces BEVFusion's CUDA ``bev_pool``)."""
from __future__ import annotations

import torch


def splat(values: torch.Tensor, index: torch.Tensor, num_cells: int, mean: bool = False) -> torch.Tensor:
    """Sum (or average) point features into cells.

    Args:
        values: ``[B, P, C]`` point features.
        index: ``[B, P]`` long cell index per point in ``[0, num_cells]``; ``num_cells`` means "discard".
        num_cells: number of real cells.
        mean: divide each cell by its number of points instead of summing.

    Returns:
        ``[B, num_cells, C]`` pooled features (empty cells are 0).
    """
    batch, points, channels = values.shape
    slots = num_cells + 1
    flat_index = (index + slots * torch.arange(batch, device=index.device)[:, None]).reshape(-1)
    pooled = values.new_zeros(batch * slots, channels).index_add_(0, flat_index, values.reshape(-1, channels))
    pooled = pooled.view(batch, slots, channels)[:, :num_cells]
    if mean:
        counts = torch.bincount(flat_index, minlength=batch * slots).view(batch, slots)[:, :num_cells]
        pooled = pooled / counts.clamp_min(1).to(values.dtype)[..., None]
    return pooled
