"""Box geometry shared by the converters: parameters of a scaled-cube transform and point-in-box counts.

A box transform is a 4x4 ``[R diag(l, w, h) | T; 0 0 0 1]`` mapping the unit cube (±0.5, local x = length/heading,
y = width, z = height) into some z-up frame (datasets.md §2.12, C8).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def box_parameters(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre (3,), size (3,) = (l, w, h) and yaw about +z of a box ``transform`` (4, 4) (roll/pitch dropped)."""
    matrix = np.asarray(transform, dtype=np.float64)[:3]
    size = np.linalg.norm(matrix[:, :3], axis=0)
    return matrix[:, 3].copy(), size, float(np.arctan2(matrix[1, 0], matrix[0, 0]))


def count_points_in_boxes(points: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Number of ``points`` (N, 3) inside each box ``transforms`` (B, 4, 4) of the same frame -> (B,) int64.

    A point is inside when its unit-cube coordinates are all within ±0.5 (boundary included). Candidates come from a
    k-d tree over the points' xy within each box's bounding radius, then the exact test.
    """
    points = np.asarray(points, dtype=np.float64)
    transforms = np.asarray(transforms, dtype=np.float64).reshape(-1, 4, 4)
    counts = np.zeros(len(transforms), dtype=np.int64)
    if not len(points) or not len(transforms):
        return counts
    radii = 0.5 * np.linalg.norm(transforms[:, :3, :3], axis=1).sum(axis=1) * (1 + 1e-9)
    tree = cKDTree(points[:, :2], balanced_tree=False, compact_nodes=False)
    candidates = tree.query_ball_point(transforms[:, :2, 3], radii, return_sorted=False)
    for index, (transform, near) in enumerate(zip(transforms, candidates)):
        if near:
            local = np.linalg.solve(transform[:3, :3], (points[near] - transform[:3, 3]).T)
            counts[index] = int(np.all(np.abs(local) <= 0.5, axis=0).sum())
    return counts


def box_transform(box: np.ndarray) -> np.ndarray:
    """[x, y, z, l, w, h, yaw] -> 4x4 scaled-cube transform in the LiDAR frame."""
    c, s = np.cos(box[6]), np.sin(box[6])
    out = np.eye(4)
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag(box[3:6])
    out[:3, 3] = box[:3]
    return out
