"""CenterNet heatmap targets: CornerNet's Gaussian radius and max-merged Gaussian peaks."""
from __future__ import annotations

import math

import torch


def gaussian_radius(length: float, width: float, min_overlap: float = 0.1) -> float:
    """Radius (cells) keeping IoU >= ``min_overlap`` for a box of ``length x width`` cells.

    CornerNet's three quadratics, with the roots taken as ``(b + sqrt(b^2 - 4ac)) / 2`` as in every public
    CenterPoint implementation (kept for parity).
    """
    h, w, o = length, width, min_overlap
    b1, c1 = h + w, w * h * (1 - o) / (1 + o)
    r1 = (b1 + math.sqrt(b1 * b1 - 4 * c1)) / 2
    b2, c2 = 2 * (h + w), (1 - o) * w * h
    r2 = (b2 + math.sqrt(b2 * b2 - 16 * c2)) / 2
    a3, b3, c3 = 4 * o, -2 * o * (h + w), (o - 1) * w * h
    r3 = (b3 + math.sqrt(b3 * b3 - 4 * a3 * c3)) / 2
    return min(r1, r2, r3)


def draw_gaussian(heatmap: torch.Tensor, centre: tuple[int, int], radius: int) -> None:
    """Max-merge ``exp(-(dx^2 + dy^2) / (2 sigma^2))``, sigma = (2r + 1) / 6, at ``centre = (col, row)`` into
    ``heatmap [ny, nx]`` in place."""
    sigma = (2 * radius + 1) / 6
    col, row = centre
    height, width = heatmap.shape
    left, right = min(col, radius), min(width - col, radius + 1)
    top, bottom = min(row, radius), min(height - row, radius + 1)
    if left + right <= 0 or top + bottom <= 0:
        return
    dy = torch.arange(-top, bottom, dtype=heatmap.dtype, device=heatmap.device)
    dx = torch.arange(-left, right, dtype=heatmap.dtype, device=heatmap.device)
    peak = torch.exp(-(dy[:, None] ** 2 + dx[None, :] ** 2) / (2 * sigma * sigma))
    region = heatmap[row - top: row + bottom, col - left: col + right]
    torch.maximum(region, peak, out=region)
