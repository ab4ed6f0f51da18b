"""Box geometry shared by the converters: parameters of a scaled-cube transform and point-in-box counts.

A box transform is a 4x4 ``[R diag(l, w, h) | T; 0 0 0 1]`` mapping the unit cube (±0.5, local x = length/heading,
y = width, z = height) into some z-up frame (datasets.md §2.12, C8).
"""
from __future__ import annotations

import numpy as np

CELL_M = 2.0    # grid cell of the candidate search in count_points_in_boxes


def box_parameters(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre (3,), size (3,) = (l, w, h) and yaw about +z of a box ``transform`` (4, 4) (roll/pitch dropped)."""
    matrix = np.asarray(transform, dtype=np.float64)[:3]
    size = np.linalg.norm(matrix[:, :3], axis=0)
    return matrix[:, 3].copy(), size, float(np.arctan2(matrix[1, 0], matrix[0, 0]))


def count_points_in_boxes(points: np.ndarray, transforms: np.ndarray, cell: float = CELL_M) -> np.ndarray:
    """Number of ``points`` (N, 3) inside each box ``transforms`` (B, 4, 4) of the same frame -> (B,) int64.

    A point is inside when its unit-cube coordinates are all within ±0.5 (boundary included). Candidates come from
    :func:`grid_candidates`; each box's candidates are then tested exactly with one matrix product. (Reductions run
    on 1-D columns: numpy reduces an (N, 2) or (N, 3) array along its long axis several times slower.)
    """
    points = np.asarray(points, dtype=np.float64)
    transforms = np.asarray(transforms, dtype=np.float64).reshape(-1, 4, 4)
    counts = np.zeros(len(transforms), dtype=np.int64)
    if not len(points) or not len(transforms):
        return counts
    linear, centre = transforms[:, :3, :3], transforms[:, :3, 3]
    half = 0.5 * np.abs(linear[:, :2]).sum(axis=2) * (1 + 1e-9) + 1e-9       # xy half-extent of each box
    box, candidate = grid_candidates(points[:, 0], points[:, 1], centre[:, :2] - half, centre[:, :2] + half, cell)
    inverse = np.linalg.inv(linear)
    bounds = np.searchsorted(box, np.arange(len(transforms) + 1))
    for index in np.flatnonzero(bounds[1:] > bounds[:-1]):
        local = np.abs((points[candidate[bounds[index]:bounds[index + 1]]] - centre[index]) @ inverse[index].T)
        counts[index] = np.count_nonzero((local[:, 0] <= 0.5) & (local[:, 1] <= 0.5) & (local[:, 2] <= 0.5))
    return counts


def grid_candidates(x: np.ndarray, y: np.ndarray, low: np.ndarray, high: np.ndarray,
                    cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(box index, point index) pairs, grouped by box, of the points (``x``, ``y``) (N,) in cells of ``cell`` metres
    that meet each box's rectangle ``low``..``high`` (B, 2). The points are sorted by cell key (column-major), so a
    box's cells in one grid column are one sorted range; every range is found and expanded without a Python loop."""
    x0, y0 = x.min(), y.min()
    column_of, row_of = np.floor((x - x0) / cell).astype(np.int64), np.floor((y - y0) / cell).astype(np.int64)
    last_column, rows = int(column_of.max()), int(row_of.max()) + 1
    key = column_of * rows + row_of
    order = np.argsort(key, kind="stable")
    key = key[order]
    origin = np.array([x0, y0])
    first = np.maximum(np.floor((low - origin) / cell).astype(np.int64), 0)
    last = np.minimum(np.floor((high - origin) / cell).astype(np.int64), [last_column, rows - 1])
    columns = np.maximum(last[:, 0] - first[:, 0] + 1, 0) * (last[:, 1] >= first[:, 1])
    box = np.repeat(np.arange(len(low)), columns)
    column = first[box, 0] + np.arange(len(box)) - np.repeat(np.cumsum(columns) - columns, columns)
    start = np.searchsorted(key, column * rows + first[box, 1], side="left")
    lengths = np.searchsorted(key, column * rows + last[box, 1], side="right") - start
    offsets = np.repeat(start - (np.cumsum(lengths) - lengths), lengths) + np.arange(int(lengths.sum()))
    return np.repeat(box, lengths), order[offsets]


def box_transform(box: np.ndarray) -> np.ndarray:
    """[x, y, z, l, w, h, yaw] -> 4x4 scaled-cube transform in the LiDAR frame."""
    c, s = np.cos(box[6]), np.sin(box[6])
    out = np.eye(4)
    out[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag(box[3:6])
    out[:3, 3] = box[:3]
    return out
