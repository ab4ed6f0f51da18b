import math

import pytest
import torch

from fusion.geometry.grids import CartesianGrid, PolarGrid


def test_cartesian_centres_and_flat_index():
    grid = CartesianGrid(-4.0, 4.0, -2.0, 6.0, 0.5, 1.0)
    assert grid.shape == (8, 16)
    x, y = grid.cell_centres(dtype=torch.float64)
    assert x[0, 0] == -3.75 and y[0, 0] == -1.5  # x = x0 + (col + 0.5) dx, y = y0 + (row + 0.5) dy
    assert x[0, 1] - x[0, 0] == 0.5 and y[1, 0] - y[0, 0] == 1.0  # columns are x, rows are y
    points = torch.stack([x, y, torch.zeros_like(x)], -1)
    index, inside = grid.cell_index(points)
    assert inside.all()
    assert torch.equal(index, torch.arange(grid.num_cells).view(grid.shape))  # row * nx + col
    edge, inside = grid.cell_index(torch.tensor([[4.0, 0.0, 0.0], [-4.0, -2.0, 0.0], [0.0, 0.0, 10.0]]))
    assert inside.tolist() == [False, True, False]  # half-open cells and z slab


def test_polar_centres_and_seam():
    grid = PolarGrid(0.0, 8.0, 8, 16)
    rho, phi = grid.cell_centres(dtype=torch.float64)
    assert rho[0, 0] == 0.5 and math.isclose(phi[0, 0], -math.pi + math.pi / 16)
    points = torch.stack([rho * torch.cos(phi), rho * torch.sin(phi), torch.zeros_like(rho)], -1)
    index, inside = grid.cell_index(points)
    assert inside.all() and torch.equal(index, torch.arange(grid.num_cells).view(grid.shape))
    # azimuth pi (straight behind, y = +0) wraps to column 0, -pi also column 0
    index, _ = grid.cell_index(torch.tensor([[-3.2, 0.0, 0.0], [-3.2, -0.0, 0.0], [-3.2, -1e-9, 0.0]]))
    assert index.tolist() == [3 * 16, 3 * 16, 3 * 16]


def test_bad_grid_is_rejected():
    with pytest.raises(ValueError):
        CartesianGrid(0.0, 1.0, 0.0, 1.0, 0.3, 0.5)
