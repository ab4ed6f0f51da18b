"""Cylinder3D-style LiDAR encoder: a cylindrical (rho, phi, z) voxel partition and asymmetric sparse convolutions,
densified into a polar BEV.

Points (ego frame: x forward, y left, z up) -> cylindrical coordinates ``rho = sqrt(x^2 + y^2)``,
``phi = atan2(y, x)`` in ``[-pi, pi)``, ``z`` -> voxels ``(z, rho, phi)`` whose (rho, phi) cells are the polar BEV
cells divided ``2 ** len(stages)`` times -> a point-wise MLP on each point's cylindrical and Cartesian decoration,
max-pooled per voxel -> an asymmetric context block -> one down-sampling stage per entry of ``stages`` (asymmetric
residual block + stride-2 sparse convolution, halving rho, phi and z) -> densified and flattened over z: polar BEV
``[B, C_last * nz_out, Nrho, Nphi]`` on ``grid`` (rows = radius, columns = azimuth; docs/conventions.md §4).

With ``stages = ()`` the voxels are the polar BEV cells with one z layer and no sparse convolution runs: polar pillars
(the point MLP max-pooled per polar cell), the CPU-size LiDAR stream of PolarBEVFusion.

Kernel shapes follow this package's sparse layout ``(kz, krho, kphi)``: Cylinder3D's ``1x3x3`` (rho x phi x z)
convolution is ``(3, 1, 3)`` here and its ``3x1x3`` is ``(3, 3, 1)``. Sparse convolutions do not wrap across the
+-pi seam (nor do Cylinder3D's); the polar BEV decoder after this encoder pads azimuth circularly.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from fusion.geometry.grids import PolarGrid
from fusion.ops.sparse_conv import SparseConv3d, SparseTensor, dense
from fusion.ops.spconv_backend import check_backend, select_backend, to_spconv_tensor
from fusion.ops.voxelize import voxelize

ALONG_PHI = (3, 1, 3)  # Cylinder3D's 1x3x3: across z and azimuth
ALONG_RHO = (3, 3, 1)  # Cylinder3D's 3x1x3: across z and radius
DECORATION = 8  # (phi, rho, z) offsets from the voxel centre, (phi, rho, z), (x, y); then the features beyond xyz


def cylindrical(points: torch.Tensor) -> torch.Tensor:
    """``[P, >=3]`` ego points (x, y, z first) -> ``[P, 3]`` ``(phi, rho, z)`` with phi in ``[-pi, pi)``."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    phi = torch.atan2(y, x)
    phi = torch.where(phi >= math.pi, phi - 2 * math.pi, phi)
    return torch.stack([phi, torch.sqrt(x * x + y * y), z], dim=1)


class _SparseNormAct(nn.Module):
    """Sparse convolution, LeakyReLU, BatchNorm (Cylinder3D's order)."""

    def __init__(self, conv: SparseConv3d):
        super().__init__()
        self.conv = conv
        self.norm = nn.BatchNorm1d(conv.weight.shape[-1], eps=1e-3, momentum=0.01)

    def forward(self, x):
        x = self.conv(x)
        return x.replace_feature(self.norm(nn.functional.leaky_relu(x.features)))


class AsymmetricBlock(nn.Module):
    """Cylinder3D's asymmetric residual block: ``phi-then-rho`` and ``rho-then-phi`` branches of submanifold
    convolutions, summed. ``[V, C_in]`` -> ``[V, C_out]`` at the same sites."""

    def __init__(self, in_channels: int, out_channels: int, indice_key: str):
        super().__init__()

        def conv(c_in, kernel, key):
            return _SparseNormAct(SparseConv3d(c_in, out_channels, kernel, submanifold=True,
                                               indice_key=f"{indice_key}-{key}"))

        self.phi_first = nn.Sequential(conv(in_channels, ALONG_PHI, "phi"), conv(out_channels, ALONG_RHO, "rho"))
        self.rho_first = nn.Sequential(conv(in_channels, ALONG_RHO, "rho"), conv(out_channels, ALONG_PHI, "phi"))

    def forward(self, x):
        return x.replace_feature(self.phi_first(x).features + self.rho_first(x).features)


class CylinderEncoder(nn.Module):
    """Points -> polar BEV ``[B, C, Nrho, Nphi]`` on ``grid`` through a cylindrical voxel partition.

    Args:
        point_features: F, the per-point features (x, y, z, intensity, ...).
        grid: the output polar BEV grid; its z slab bounds the voxels.
        voxel_z: voxel height (ignored for polar pillars, ``stages = ()``).
        point_channels: widths of the point-wise MLP; the last one is the voxel feature width.
        stages: output channels of the down-sampling stages (each halves rho, phi and z).
        backend: ``auto`` (spconv for CUDA inputs when importable, else torch), ``spconv`` or ``torch``.
    """

    polar = True

    def __init__(self, point_features: int, grid: PolarGrid, voxel_z: float = 0.5,
                 point_channels: tuple[int, ...] = (64, 128, 32), stages: tuple[int, ...] = (64, 128),
                 backend: str = "auto"):
        super().__init__()
        check_backend(backend)
        self.backend = backend
        self.grid = grid
        factor = 2 ** len(stages)
        layers = round((grid.z1 - grid.z0) / voxel_z) if stages else 1
        if layers % factor or layers < factor:
            raise ValueError(f"cylinder encoder: {layers} z layers are not divisible by the stages' {factor}")
        self.shape = (layers, grid.n_rho * factor, grid.n_phi * factor)
        self.voxel_size = (grid.d_phi / factor, grid.d_rho / factor, (grid.z1 - grid.z0) / layers)
        mlp, width = [], DECORATION + point_features - 3
        for channels in point_channels:
            mlp += [nn.Linear(width, channels, bias=False), nn.BatchNorm1d(channels, eps=1e-3, momentum=0.01),
                    nn.ReLU(inplace=True)]
            width = channels
        self.point_mlp = nn.Sequential(*mlp)
        self.context = AsymmetricBlock(width, width, "context") if stages else None
        self.stages = nn.ModuleList()
        for index, channels in enumerate(stages):
            self.stages.append(nn.Sequential(AsymmetricBlock(width, channels, f"stage{index}"),
                                             _SparseNormAct(SparseConv3d(channels, channels, 3, 2, 1))))
            width = channels
        self.out_shape = (layers // factor, grid.n_rho, grid.n_phi)
        self.out_channels = width * self.out_shape[0]

    def backend_for(self, device: torch.device) -> str:
        """The sparse backend (``spconv`` or ``torch``) that runs inputs on ``device``."""
        return select_backend(self.backend, device)

    def voxel_features(self, points: torch.Tensor, batch_index: torch.Tensor):
        """Max-pooled point-MLP features ``[V, C]`` of the occupied voxels and their ``[V, 4]`` ``(b, z, rho, phi)``
        coordinates, or None for fewer than two points inside the grid (BatchNorm needs a batch)."""
        grid = self.grid
        cyl = cylindrical(points)
        voxels = voxelize(torch.cat([cyl, points[:, 3:]], 1), batch_index, (-math.pi, grid.rho0, grid.z0),
                          self.voxel_size, self.shape)
        kept = voxels.point_voxel >= 0
        if int(kept.sum()) < 2:
            return None
        voxel = voxels.point_voxel[kept]
        cell = voxels.coords[voxel, 1:].flip(-1).to(points.dtype)  # (phi, rho, z) index
        origin = cyl.new_tensor((-math.pi, grid.rho0, grid.z0))
        centre = origin + (cell + 0.5) * cyl.new_tensor(self.voxel_size)
        decorated = torch.cat([cyl[kept] - centre, cyl[kept], points[kept, :2], points[kept, 3:]], 1)
        features = self.point_mlp(decorated)
        pooled = features.new_full((voxels.coords.shape[0], features.shape[1]), float("-inf")).scatter_reduce(
            0, voxel[:, None].expand_as(features), features, reduce="amax", include_self=True)
        return torch.where(torch.isinf(pooled), torch.zeros_like(pooled), pooled), voxels.coords

    def forward(self, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int) -> torch.Tensor:
        """points ``[P, F]``, batch_index ``[P]`` -> polar BEV ``[B, C, Nrho, Nphi]``."""
        voxels = self.voxel_features(points, batch_index)
        if voxels is None:
            return points.new_zeros(batch_size, self.out_channels, *self.grid.shape)
        features, coords = voxels
        if self.context is None:
            return dense(features, coords, self.out_shape, batch_size).flatten(1, 2)
        if self.backend_for(points.device) == "spconv":
            x = to_spconv_tensor(features, coords, self.shape, batch_size)
        else:
            x = SparseTensor(features, coords, self.shape, batch_size)
        x = self.context(x)
        for stage in self.stages:
            x = stage(x)
        coords = x.coords if isinstance(x, SparseTensor) else x.indices  # spconv's own dense() is wrong on torch >= 2.9
        return dense(x.features, coords, self.out_shape, batch_size).flatten(1, 2)  # [B, C * nz, Nrho, Nphi]
