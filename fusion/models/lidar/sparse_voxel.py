"""SECOND / VoxelNet-style sparse voxel encoder (BEVFusion's ``SparseEncoder`` layout) on pure-PyTorch sparse conv.

Voxels -> four stages of submanifold basic blocks, the first three ending in a stride-2 sparse conv -> a final
z-stride-2 conv -> densified and flattened over z: Cartesian BEV ``[B, C_last * nz_out, ny / 8, nx / 8]``.
"""
from __future__ import annotations

import torch
from torch import nn

from fusion.geometry.grids import CartesianGrid
from fusion.ops.sparse_conv import SparseConv3d, SparseTensor
from fusion.ops.voxelize import voxelize


class _SparseBNReLU(nn.Module):
    def __init__(self, conv: SparseConv3d, channels: int, relu: bool = True):
        super().__init__()
        self.conv = conv
        self.norm = nn.BatchNorm1d(channels, eps=1e-3, momentum=0.01)
        self.relu = relu

    def forward(self, x: SparseTensor) -> SparseTensor:
        x = self.conv(x)
        features = self.norm(x.features)
        x.features = torch.relu(features) if self.relu else features
        return x


class _SparseBasicBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.first = _SparseBNReLU(SparseConv3d(channels, channels, 3, submanifold=True), channels)
        self.second = _SparseBNReLU(SparseConv3d(channels, channels, 3, submanifold=True), channels, relu=False)

    def forward(self, x: SparseTensor) -> SparseTensor:
        identity = x.features
        out = self.second(self.first(x))
        out.features = torch.relu(out.features + identity)
        return out


class SparseVoxelEncoder(nn.Module):
    """Points -> mean-feature voxels -> sparse SECOND encoder -> BEV at 1/8 of the voxel grid.

    Args:
        point_features: F, the per-point features.
        grid: the output BEV grid; the voxel grid is 8x finer in x and y.
        voxel_z: voxel height; the z slab of ``grid`` is split into ``(z1 - z0) / voxel_z + 1`` layers (mmdet3d's
            extra top layer).
        stages: channels per stage; BEVFusion's ``((16, 16, 32), (32, 32, 64), (64, 64, 128), (128, 128))``.
        max_voxels: random cap per sample, or None.
    """

    def __init__(self, point_features: int, grid: CartesianGrid, voxel_z: float = 0.2,
                 stages: tuple[tuple[int, ...], ...] = ((16, 16, 32), (32, 32, 64), (64, 64, 128), (128, 128)),
                 max_voxels: int | None = None):
        super().__init__()
        self.grid = grid
        self.voxel_size = (grid.dx / 8, grid.dy / 8, voxel_z)
        self.shape = (round((grid.z1 - grid.z0) / voxel_z) + 1, grid.ny * 8, grid.nx * 8)
        self.max_voxels = max_voxels
        first = stages[0][0]
        self.conv_input = _SparseBNReLU(SparseConv3d(point_features, first, 3, submanifold=True), first)
        layers, width = [], first
        paddings = [(1, 1, 1), (1, 1, 1), (0, 1, 1)]
        for index, stage in enumerate(stages):
            for position, channels in enumerate(stage):
                downsample = position == len(stage) - 1 and index != len(stages) - 1
                if downsample:
                    layers.append(_SparseBNReLU(SparseConv3d(width, channels, 3, 2, paddings[index]), channels))
                else:
                    layers.append(_SparseBasicBlock(width))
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
        self.out_channels = width * shape[0]

    def forward(self, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
        """points ``[P, F]``, batch_index ``[P]`` -> ``[B, C, ny, nx]``."""
        grid = self.grid
        voxels = voxelize(points, batch_index, (grid.x0, grid.y0, grid.z0), self.voxel_size, self.shape,
                          self.max_voxels)
        if voxels.coords.shape[0] < 2:
            return points.new_zeros(batch_size, self.out_channels, *grid.shape)
        x = SparseTensor(voxels.mean, voxels.coords, self.shape, batch_size)
        x = self.conv_out(self.layers(self.conv_input(x)))
        dense = x.dense()  # [B, C, nz, ny, nx]
        return dense.flatten(1, 2)
