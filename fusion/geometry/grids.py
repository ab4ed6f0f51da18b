"""BEV grid definitions: the one place where the tensor layouts and cell conventions are stated.

Ego frame: x forward, y left, z up (metres).

* Cartesian BEV tensors are ``[B, C, ny, nx]``: rows are y, columns are x. Cell ``(row, col)`` covers
  ``[x0 + col*dx, x0 + (col+1)*dx) x [y0 + row*dy, y0 + (row+1)*dy)`` and its centre is
  ``x = x0 + (col + 0.5)*dx``, ``y = y0 + (row + 0.5)*dy``. The flat cell index is ``row*nx + col``.
* Polar BEV tensors are ``[B, C, Nrho, Nphi]``: rows are radius, columns are azimuth ``phi = atan2(y, x)`` in
  ``[-pi, pi)``. Cell ``(i, j)`` has centre ``rho = rho0 + (i + 0.5)*drho``, ``phi = -pi + (j + 0.5)*dphi``; the flat
  index is ``i*Nphi + j``; azimuth wraps, so ``phi = pi`` falls in column 0.

Both grids keep one height slab ``[z0, z1)``; points outside it are not part of the grid.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class CartesianGrid:
    """Regular x-y grid over ``[x0, x1) x [y0, y1)`` with one z slab ``[z0, z1)``."""

    x0: float
    x1: float
    y0: float
    y1: float
    dx: float
    dy: float
    z0: float = -10.0
    z1: float = 10.0

    def __post_init__(self):
        for name, lo, hi, step in (("x", self.x0, self.x1, self.dx), ("y", self.y0, self.y1, self.dy)):
            cells = (hi - lo) / step
            if step <= 0 or hi <= lo or abs(cells - round(cells)) > 1e-6:
                raise ValueError(f"CartesianGrid: {name} range [{lo}, {hi}) is not a whole number of {step} cells")
        if self.z1 <= self.z0:
            raise ValueError(f"CartesianGrid: empty z slab [{self.z0}, {self.z1})")

    @property
    def nx(self) -> int:
        return round((self.x1 - self.x0) / self.dx)

    @property
    def ny(self) -> int:
        return round((self.y1 - self.y0) / self.dy)

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``, the trailing shape of the BEV tensor."""
        return self.ny, self.nx

    @property
    def num_cells(self) -> int:
        return self.nx * self.ny

    def cell_centres(self, dtype=torch.float32, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Cell-centre coordinates ``(x, y)``, each ``[ny, nx]``."""
        xs = self.x0 + (torch.arange(self.nx, dtype=dtype, device=device) + 0.5) * self.dx
        ys = self.y0 + (torch.arange(self.ny, dtype=dtype, device=device) + 0.5) * self.dy
        y, x = torch.meshgrid(ys, xs, indexing="ij")
        return x, y

    def cell_index(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat cell index of points ``(..., 3)`` -> ``(index (...,) long, inside (...,) bool)``.

        ``index`` is only meaningful where ``inside``; elsewhere it is clamped into range.
        """
        x, y, z = points.unbind(-1)
        col = torch.floor((x - self.x0) / self.dx)
        row = torch.floor((y - self.y0) / self.dy)
        inside = (col >= 0) & (col < self.nx) & (row >= 0) & (row < self.ny) & (z >= self.z0) & (z < self.z1)
        col = col.clamp(0, self.nx - 1).long()
        row = row.clamp(0, self.ny - 1).long()
        return row * self.nx + col, inside


@dataclass(frozen=True)
class PolarGrid:
    """Polar grid: ``n_rho`` rings over ``[rho0, rho1)`` times ``n_phi`` azimuth sectors over ``[-pi, pi)``."""

    rho0: float
    rho1: float
    n_rho: int
    n_phi: int
    z0: float = -10.0
    z1: float = 10.0

    def __post_init__(self):
        if self.rho0 < 0 or self.rho1 <= self.rho0 or self.n_rho < 1 or self.n_phi < 2:
            raise ValueError(f"PolarGrid: bad extent rho [{self.rho0}, {self.rho1}) x {self.n_rho}, {self.n_phi} sectors")
        if self.z1 <= self.z0:
            raise ValueError(f"PolarGrid: empty z slab [{self.z0}, {self.z1})")

    @property
    def d_rho(self) -> float:
        return (self.rho1 - self.rho0) / self.n_rho

    @property
    def d_phi(self) -> float:
        return 2.0 * math.pi / self.n_phi

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_rho, n_phi)``, the trailing shape of the polar BEV tensor."""
        return self.n_rho, self.n_phi

    @property
    def num_cells(self) -> int:
        return self.n_rho * self.n_phi

    def cell_centres(self, dtype=torch.float32, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Cell-centre polar coordinates ``(rho, phi)``, each ``[n_rho, n_phi]``."""
        rho = self.rho0 + (torch.arange(self.n_rho, dtype=dtype, device=device) + 0.5) * self.d_rho
        phi = -math.pi + (torch.arange(self.n_phi, dtype=dtype, device=device) + 0.5) * self.d_phi
        rho, phi = torch.meshgrid(rho, phi, indexing="ij")
        return rho, phi

    def cell_index(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat polar cell index of ego points ``(..., 3)`` -> ``(index (...,) long, inside (...,) bool)``."""
        x, y, z = points.unbind(-1)
        rho = torch.sqrt(x * x + y * y)
        phi = torch.atan2(y, x)
        ring = torch.floor((rho - self.rho0) / self.d_rho)
        sector = torch.remainder(torch.floor((phi + math.pi) / self.d_phi), self.n_phi)
        inside = (ring >= 0) & (ring < self.n_rho) & (z >= self.z0) & (z < self.z1)
        ring = ring.clamp(0, self.n_rho - 1).long()
        return ring * self.n_phi + sector.long(), inside


BEVGrid = CartesianGrid | PolarGrid

