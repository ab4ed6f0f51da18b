"""Dynamic voxelisation with ``torch.unique`` + ``index_add_`` (replaces mmcv's CUDA voxel ops)."""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Voxels:
    """Occupied voxels of a batch of point clouds.

    Attributes:
        coords: ``[V, 4]`` long ``(batch, z, y, x)`` voxel indices, sorted by flat key.
        mean: ``[V, F]`` mean of the point features in each voxel.
        counts: ``[V]`` number of points per voxel.
        point_voxel: ``[P]`` voxel of each input point, -1 for points outside the grid or in dropped voxels.
    """

    coords: torch.Tensor
    mean: torch.Tensor
    counts: torch.Tensor
    point_voxel: torch.Tensor


def voxel_coords(points: torch.Tensor, origin: tuple[float, float, float], voxel_size: tuple[float, float, float],
                 shape: tuple[int, int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer ``(z, y, x)`` voxel of points ``[P, >=3]`` (x, y, z first) -> ``([P, 3] long, inside [P] bool)``.

    Voxel ``(k, i, j)`` covers ``origin + [j, j+1) * vx`` in x, likewise y with i and z with k; ``shape`` is
    ``(nz, ny, nx)``.
    """
    xyz = points[:, :3]
    origin_t = xyz.new_tensor(origin)
    size_t = xyz.new_tensor(voxel_size)
    index = torch.floor((xyz - origin_t) / size_t).long().flip(-1)  # (x, y, z) -> (z, y, x)
    limits = torch.tensor(shape, device=points.device)
    inside = ((index >= 0) & (index < limits)).all(-1)
    return index, inside


def voxelize(points: torch.Tensor, batch_index: torch.Tensor, origin: tuple[float, float, float],
             voxel_size: tuple[float, float, float], shape: tuple[int, int, int], max_voxels: int | None = None,
             generator: torch.Generator | None = None) -> Voxels:
    """Group points ``[P, F]`` (x, y, z, ... first) of samples ``batch_index [P]`` into voxels of a ``(nz, ny, nx)`` grid.

    With ``max_voxels``, a random subset of that many voxels per batch is kept (``torch.randperm``).
    """
    index, inside = voxel_coords(points, origin, voxel_size, shape)
    nz, ny, nx = shape
    key = ((batch_index * nz + index[:, 0]) * ny + index[:, 1]) * nx + index[:, 2]
    key = torch.where(inside, key, torch.full_like(key, -1))
    unique_keys, inverse = torch.unique(key, return_inverse=True)
    if unique_keys.numel() and unique_keys[0] < 0:  # drop the "outside" bucket
        unique_keys, inverse = unique_keys[1:], inverse - 1
    if max_voxels is not None:
        unique_keys, inverse = _cap_voxels(unique_keys, inverse, nz * ny * nx, max_voxels, generator)
    kept = inverse >= 0
    counts = torch.bincount(inverse[kept], minlength=unique_keys.numel())
    sums = points.new_zeros(unique_keys.numel(), points.shape[1]).index_add_(0, inverse[kept], points[kept])
    mean = sums / counts.clamp_min(1)[:, None].to(points.dtype)
    coords = torch.stack([unique_keys // (nz * ny * nx), unique_keys // (ny * nx) % nz, unique_keys // nx % ny,
                          unique_keys % nx], dim=1)
    return Voxels(coords, mean, counts, inverse)


def _cap_voxels(keys, inverse, cells_per_sample, max_voxels, generator):
    batch = keys // cells_per_sample
    keep = torch.zeros_like(keys, dtype=torch.bool)
    for sample in torch.unique(batch):
        members = torch.nonzero(batch == sample).squeeze(1)
        if members.numel() > max_voxels:
            members = members[torch.randperm(members.numel(), generator=generator)[:max_voxels].to(members.device)]
        keep[members] = True
    remap = torch.cumsum(keep.long(), 0) - 1
    new_inverse = torch.where(inverse >= 0, torch.where(keep[inverse.clamp_min(0)], remap[inverse.clamp_min(0)], -1),
                              inverse)
    return keys[keep], new_inverse
