"""SECOND / VoxelNet-style sparse voxel encoder (BEVFusion's ``SparseEncoder`` layout) on pure-PyTorch sparse conv
or spconv (same parameters, :mod:`fusion.ops.spconv_backend`).

Voxels -> four stages of submanifold basic blocks, the first three ending in a stride-2 sparse conv -> a final
z-stride-2 conv -> densified and flattened over z: Cartesian BEV ``[B, C_last * nz_out, ny / 8, nx / 8]``.
"""
from __future__ import annotations

import torch
from torch import nn

from fusion.geometry.grids import CartesianGrid
from fusion.ops.sparse_conv import SparseConv3d, SparseTensor, dense
from fusion.ops.spconv_backend import check_backend, select_backend, to_spconv_tensor
from fusion.ops.voxelize import voxelize


class _SparseBNReLU(nn.Module):
    def __init__(self, conv: SparseConv3d, channels: int, relu: bool = True):
        super().__init__()
        self.conv = conv
        self.norm = nn.BatchNorm1d(channels, eps=1e-3, momentum=0.01)
        self.relu = relu

    def forward(self, x):
        x = self.conv(x)
        features = self.norm(x.features)
        return x.replace_feature(torch.relu(features) if self.relu else features)


class _SparseBasicBlock(nn.Module):
    def __init__(self, channels: int, indice_key: str):
        super().__init__()
        self.first = _SparseBNReLU(_submanifold(channels, channels, indice_key), channels)
        self.second = _SparseBNReLU(_submanifold(channels, channels, indice_key), channels, relu=False)

    def forward(self, x):
        identity = x.features
        out = self.second(self.first(x))
        return out.replace_feature(torch.relu(out.features + identity))


def _submanifold(in_channels: int, out_channels: int, indice_key: str) -> SparseConv3d:
    return SparseConv3d(in_channels, out_channels, 3, submanifold=True, indice_key=indice_key)


class SparseVoxelEncoder(nn.Module):
    """Points -> mean-feature voxels -> sparse SECOND encoder -> BEV at 1/8 of the voxel grid.

    Args:
        point_features: F, the per-point features.
        grid: the output BEV grid; the voxel grid is 8x finer in x and y.
        voxel_z: voxel height; the z slab of ``grid`` is split into ``(z1 - z0) / voxel_z + 1`` layers (mmdet3d's
            extra top layer).
        stages: channels per stage; BEVFusion's ``((16, 16, 32), (32, 32, 64), (64, 64, 128), (128, 128))``.
        max_voxels: random cap per sample, or None.
        backend: ``auto`` (spconv for CUDA inputs when importable, else torch), ``spconv`` or ``torch``.
    """

    def __init__(self, point_features: int, grid: CartesianGrid, voxel_z: float = 0.2,
                 stages: tuple[tuple[int, ...], ...] = ((16, 16, 32), (32, 32, 64), (64, 64, 128), (128, 128)),
                 max_voxels: int | None = None, backend: str = "auto"):
        super().__init__()
        check_backend(backend)
        self.backend = backend
        self.grid = grid
        self.voxel_size = (grid.dx / 8, grid.dy / 8, voxel_z)
        self.shape = (round((grid.z1 - grid.z0) / voxel_z) + 1, grid.ny * 8, grid.nx * 8)
        self.max_voxels = max_voxels
        first = stages[0][0]
        self.conv_input = _SparseBNReLU(_submanifold(point_features, first, "subm0"), first)
        layers, width = [], first
        paddings = [(1, 1, 1), (1, 1, 1), (0, 1, 1)]
        for index, stage in enumerate(stages):
            for position, channels in enumerate(stage):
                downsample = position == len(stage) - 1 and index != len(stages) - 1
                if downsample:
                    layers.append(_SparseBNReLU(SparseConv3d(width, channels, 3, 2, paddings[index]), channels))
                else:
                    layers.append(_SparseBasicBlock(width, f"subm{index}"))
                width = channels
        self.layers = nn.Sequential(*layers)
        self.conv_out = _SparseBNReLU(SparseConv3d(width, width, (3, 1, 1), (2, 1, 1), 0), width)
        shape = self.shape
        for layer in self.layers:
            if isinstance(layer, _SparseBNReLU):
                shape = layer.conv.output_shape(shape)
        shape = self.conv_out.conv.output_shape(shape)
        if shape[1:] != grid.shape or shape[0] < 1:
            raise ValueError(f"sparse encoder output {shape[1:]} does not match the BEV grid {grid.shape} "
                             f"(or has no z layer left; use a smaller voxel_z)")
        self.out_shape = shape
        self.out_channels = width * shape[0]

    def backend_for(self, device: torch.device) -> str:
        """The sparse backend (``spconv`` or ``torch``) that runs inputs on ``device``."""
        return select_backend(self.backend, device)

    def forward(self, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
        """points ``[P, F]``, batch_index ``[P]`` -> ``[B, C, ny, nx]``."""
        grid = self.grid
        voxels = voxelize(points, batch_index, (grid.x0, grid.y0, grid.z0), self.voxel_size, self.shape,
                          self.max_voxels)
        if voxels.coords.shape[0] < 2:
            return points.new_zeros(batch_size, self.out_channels, *grid.shape)
        if self.backend_for(points.device) == "spconv":
            x = to_spconv_tensor(voxels.mean, voxels.coords, self.shape, batch_size)
        else:
            x = SparseTensor(voxels.mean, voxels.coords, self.shape, batch_size)
        x = self.conv_out(self.layers(self.conv_input(x)))
        coords = x.coords if isinstance(x, SparseTensor) else x.indices  # spconv's own dense() is wrong on torch >= 2.9
        return dense(x.features, coords, self.out_shape, batch_size).flatten(1, 2)  # [B, C * nz, ny, nx]
