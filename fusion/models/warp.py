"""Polar -> Cartesian BEV warp by bilinear ``grid_sample`` with circular padding across the +-pi seam."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from fusion.geometry.grids import CartesianGrid, PolarGrid


def polar_sampling_grid(polar: PolarGrid, cartesian: CartesianGrid) -> torch.Tensor:
    """Normalised ``grid_sample`` coordinates ``[ny, nx, 2]`` of the Cartesian cell centres in the polar tensor
    padded by one azimuth column on each side (``align_corners=False``)."""
    x, y = cartesian.cell_centres(dtype=torch.float64)
    rho = torch.sqrt(x * x + y * y)
    phi = torch.atan2(y, x)
    column = (phi + math.pi) / (2 * math.pi) * polar.n_phi + 1.0  # from the left edge of the padded tensor
    row = (rho - polar.rho0) / polar.d_rho  # from the top edge
    gx = 2.0 * column / (polar.n_phi + 2) - 1.0
    gy = 2.0 * row / polar.n_rho - 1.0
    return torch.stack([gx, gy], dim=-1).float()


def pad_azimuth(features: torch.Tensor) -> torch.Tensor:
    """Circularly pad a polar tensor ``[B, C, Nrho, Nphi]`` by one column per side -> ``[B, C, Nrho, Nphi + 2]``."""
    return torch.cat([features[..., -1:], features, features[..., :1]], dim=-1)


class PolarToCartesian(nn.Module):
    """Resample polar BEV ``[B, C, Nrho, Nphi]`` at the Cartesian cell centres -> ``[B, C, ny, nx]``.

    Cells beyond the outer ring read zeros.
    """

    def __init__(self, polar: PolarGrid, cartesian: CartesianGrid):
        super().__init__()
        self.polar = polar
        self.cartesian = cartesian
        self.register_buffer("sampling_grid", polar_sampling_grid(polar, cartesian), persistent=False)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if tuple(features.shape[-2:]) != self.polar.shape:
            raise ValueError(f"polar features {tuple(features.shape[-2:])} do not match grid {self.polar.shape}")
        grid = self.sampling_grid.to(features.dtype).expand(features.shape[0], -1, -1, -1)
        return F.grid_sample(pad_azimuth(features), grid, mode="bilinear", padding_mode="zeros", align_corners=False)
