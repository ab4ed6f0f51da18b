"""Corners of ``[M, 9]`` boxes ``(x, y, z, l, w, h, yaw, vx, vy)`` (z = centre), in nuScenes' corner order."""
from __future__ import annotations

import numpy as np

# nuScenes Box.corners: x = l/2 [1,1,1,1,-1,-1,-1,-1], y = w/2 [1,-1,-1,1,1,-1,-1,1], z = h/2 [1,1,-1,-1,1,1,-1,-1]
_SIGNS = np.array([[1, 1, 1, 1, -1, -1, -1, -1], [1, -1, -1, 1, 1, -1, -1, 1], [1, 1, -1, -1, 1, 1, -1, -1]]).T
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """``[M, 9]`` -> ``[M, 8, 3]``; corners 0-3 are the front face (+l/2), 0, 1, 4, 5 the top."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 9)
    local = _SIGNS[None] * boxes[:, None, 3:6] / 2
    c, s = np.cos(boxes[:, 6])[:, None], np.sin(boxes[:, 6])[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y, local[..., 2]], -1) + boxes[:, None, :3]
