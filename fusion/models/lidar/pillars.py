"""Pure-PyTorch dynamic pillar encoder (PointPillars-style), the CPU LiDAR path."""
from __future__ import annotations

import torch
from torch import nn

from fusion.geometry.grids import CartesianGrid
from fusion.ops.voxelize import voxelize


class PillarEncoder(nn.Module):
    """Points -> Cartesian BEV ``[B, C, ny, nx]`` with one pillar per BEV cell of ``grid``.

    Each point is decorated with its offset from the pillar's point mean and from the pillar centre, passed through a
    linear + BN + ReLU layer per PFN stage and max-pooled per pillar (``scatter_reduce``).

    Args:
        point_features: F, the per-point features (x, y, z, intensity, ...).
        channels: output channels of the PFN stages, e.g. ``(64,)``.
        grid: the BEV grid; its z slab bounds the pillars.
    """

    def __init__(self, point_features: int, channels: tuple[int, ...], grid: CartesianGrid):
        super().__init__()
        self.grid = grid
        layers, width = [], point_features + 5
        for index, out in enumerate(channels):
            last = index == len(channels) - 1
            layers.append(_PFNLayer(width, out, last))
            width = out if last else 2 * out
        self.layers = nn.ModuleList(layers)
        self.out_channels = channels[-1]

    def forward(self, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
        """points ``[P, F]``, batch_index ``[P]`` -> ``[B, C, ny, nx]``."""
        grid = self.grid
        voxels = voxelize(points, batch_index, (grid.x0, grid.y0, grid.z0), (grid.dx, grid.dy, grid.z1 - grid.z0),
                          (1, grid.ny, grid.nx))
        kept = voxels.point_voxel >= 0
        if int(kept.sum()) < 2:  # BN statistics need points; an (almost) empty sweep gives an empty canvas
            return points.new_zeros(batch_size, self.out_channels, grid.ny, grid.nx)
        pillar = voxels.point_voxel[kept]
        p = points[kept]
        coords = voxels.coords[pillar]
        centre_x = grid.x0 + (coords[:, 3].to(p.dtype) + 0.5) * grid.dx
        centre_y = grid.y0 + (coords[:, 2].to(p.dtype) + 0.5) * grid.dy
        decorated = torch.cat([p, p[:, :3] - voxels.mean[pillar, :3], (p[:, 0] - centre_x)[:, None],
                               (p[:, 1] - centre_y)[:, None]], dim=1)
        features = decorated
        for layer in self.layers:
            features = layer(features, pillar, voxels.coords.shape[0])
        pooled = features  # [V, C] after the last layer
        canvas = pooled.new_zeros(batch_size, grid.ny * grid.nx, pooled.shape[1])
        canvas[voxels.coords[:, 0], voxels.coords[:, 2] * grid.nx + voxels.coords[:, 3]] = pooled
        return canvas.permute(0, 2, 1).reshape(batch_size, -1, grid.ny, grid.nx)


class _PFNLayer(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, last: bool):
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels, bias=False)
        self.norm = nn.BatchNorm1d(out_channels, eps=1e-3, momentum=0.01)
        self.last = last

    def forward(self, features: torch.Tensor, pillar: torch.Tensor, num_pillars: int) -> torch.Tensor:
        x = torch.relu(self.norm(self.linear(features)))
        pooled = x.new_full((num_pillars, x.shape[1]), float("-inf")).scatter_reduce(
            0, pillar[:, None].expand_as(x), x, reduce="amax", include_self=True)
        pooled = torch.where(torch.isinf(pooled), torch.zeros_like(pooled), pooled)
        return pooled if self.last else torch.cat([x, pooled[pillar]], dim=1)
