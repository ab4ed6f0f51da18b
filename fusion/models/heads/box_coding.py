"""Box layout and its regression code on a Cartesian BEV grid.

Boxes are ``[M, 9]`` in the ego frame: ``(x, y, z, l, w, h, yaw, vx, vy)`` with z the box centre, l along the
heading ``yaw`` (counter-clockwise from +x), w across it. The regression code at an integer cell ``(col, row)`` is
``[u - col, v - row, z, log l, log w, log h, sin yaw, cos yaw, vx, vy]`` with ``(u, v)`` the continuous centre in
cell units, ``u = (x - x0) / dx``.
"""
from __future__ import annotations

import torch

from fusion.geometry.grids import CartesianGrid

BOX_DIM = 9
CODE_DIM = 10


def continuous_cell(boxes: torch.Tensor, grid: CartesianGrid) -> torch.Tensor:
    """``[M, 2]`` continuous ``(u, v)`` cell coordinates of box centres."""
    return torch.stack([(boxes[:, 0] - grid.x0) / grid.dx, (boxes[:, 1] - grid.y0) / grid.dy], dim=1)


def encode(boxes: torch.Tensor, cells: torch.Tensor, grid: CartesianGrid) -> torch.Tensor:
    """Boxes ``[M, 9]`` relative to integer cells ``[M, 2]`` (col, row) -> codes ``[M, 10]``."""
    uv = continuous_cell(boxes, grid)
    return torch.cat([uv - cells.to(uv.dtype), boxes[:, 2:3], torch.log(boxes[:, 3:6].clamp_min(1e-3)),
                      torch.sin(boxes[:, 6:7]), torch.cos(boxes[:, 6:7]), boxes[:, 7:9]], dim=1)


def decode(codes: torch.Tensor, cells: torch.Tensor, grid: CartesianGrid) -> torch.Tensor:
    """Codes ``[..., 10]`` at cells ``[..., 2]`` (col, row, may be fractional) -> boxes ``[..., 9]``."""
    u = cells[..., 0] + codes[..., 0]
    v = cells[..., 1] + codes[..., 1]
    x = grid.x0 + u * grid.dx
    y = grid.y0 + v * grid.dy
    yaw = torch.atan2(codes[..., 6], codes[..., 7])
    return torch.stack([x, y, codes[..., 2], *torch.exp(codes[..., 3:6]).unbind(-1), yaw, codes[..., 8],
                        codes[..., 9]], dim=-1)
