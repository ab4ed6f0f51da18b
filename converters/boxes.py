"""Box geometry shared by the converters: parameters of a scaled-cube transform and point-in-box counts.

A box transform is a 4x4 ``[R diag(l, w, h) | T; 0 0 0 1]`` mapping the unit cube (±0.5, local x = length/heading,
y = width, z = height) into some z-up frame (datasets.md §2.12, C8).
"""
from __future__ import annotations

import numpy as np

CELL_M = 1.0          # grid cell of the candidate search in count_points_in_boxes
MAX_CELLS = 1 << 16   # the cell grows where the boxes spread wider than this many cells


def box_parameters(transform: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre (3,), size (3,) = (l, w, h) and yaw about +z of a box ``transform`` (4, 4) (roll/pitch dropped)."""
    matrix = np.asarray(transform, dtype=np.float64)[:3]
    size = np.linalg.norm(matrix[:, :3], axis=0)
    return matrix[:, 3].copy(), size, float(np.arctan2(matrix[1, 0], matrix[0, 0]))


def count_points_in_boxes(points: np.ndarray, transforms: np.ndarray, cell: float = CELL_M) -> np.ndarray:
    """Number of ``points`` (N, 3) inside each box ``transforms`` (B, 4, 4) of the same frame -> (B,) int64.

    A point is inside when its unit-cube coordinates are all within ±0.5 (boundary included). The (point, box)
    candidates of :func:`candidate_pairs` are tested all at once, one column of unit-cube coordinates at a time.
    """
    points = np.asarray(points)
    transforms = np.asarray(transforms, dtype=np.float64).reshape(-1, 4, 4)
    if not len(points) or not len(transforms):
        return np.zeros(len(transforms), dtype=np.int64)
    linear, centre = transforms[:, :3, :3], transforms[:, :3, 3]
    half = 0.5 * np.abs(linear[:, :2]).sum(axis=2) * (1 + 1e-9) + 1e-9       # xy half-extent of each box
    point, box = candidate_pairs(points[:, 0], points[:, 1], centre[:, :2] - half, centre[:, :2] + half, cell)
    inverse = np.linalg.inv(linear)
    offsets = [points[point, axis] - centre[box, axis] for axis in range(3)]
    inside = np.ones(len(box), dtype=bool)
    for row in inverse.transpose(1, 0, 2):                  # (B, 3): one unit-cube coordinate of every box
        local = row[box, 0] * offsets[0]
        local += row[box, 1] * offsets[1]
        local += row[box, 2] * offsets[2]
        inside &= np.abs(local, out=local) <= 0.5
    return np.bincount(box[inside], minlength=len(transforms))


def candidate_pairs(x: np.ndarray, y: np.ndarray, low: np.ndarray, high: np.ndarray,
                    cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(point index, box index) pairs (P,), (P,) of every point (``x``, ``y``) (N,) whose grid cell meets the box's
    rectangle ``low``..``high`` (B, 2): a superset of the points inside each rectangle.

    The grid covers the rectangles (cells of ``cell`` metres, larger when that gives over ``MAX_CELLS``); the cells
    each box meets are listed per cell, and every point is looked up in its cell's list, without sorting the points.
    Points and bounds map to cells by the same monotonic arithmetic, so no point inside a rectangle is missed;
    points off the grid land in clipped cells and are at worst extra candidates.
    """
    origin = low.min(axis=0)
    extent = high.max(axis=0) - origin
    cell = max(cell, float(np.sqrt(extent[0] * extent[1] / MAX_CELLS)))
    scale = 1.0 / cell
    rows = int(extent[1] * scale) + 1
    first, last = ((low - origin) * scale).astype(np.int64), ((high - origin) * scale).astype(np.int64)
    height = last[:, 1] - first[:, 1] + 1
    per_box = (last[:, 0] - first[:, 0] + 1) * height
    box = np.repeat(np.arange(len(low)), per_box)
    step = np.arange(len(box)) - np.repeat(np.cumsum(per_box) - per_box, per_box)
    cells = (first[box, 0] + step // height[box]) * rows + first[box, 1] + step % height[box]
    boxes_by_cell = box[np.argsort(cells, kind="stable")]
    count = np.bincount(cells, minlength=(int(extent[0] * scale) + 1) * rows)
    start = np.cumsum(count) - count
    scaled = np.subtract(x, origin[0])
    scaled *= scale
    key = scaled.astype(np.int64)
    key *= rows
    np.subtract(y, origin[1], out=scaled)
    scaled *= scale
    key += scaled.astype(np.int64)
    np.clip(key, 0, len(count) - 1, out=key)
    hits = count[key]
    point = np.flatnonzero(hits)
    repeat = hits[point]
    offsets = np.repeat(start[key[point]] - (np.cumsum(repeat) - repeat), repeat) + np.arange(int(repeat.sum()))
    return np.repeat(point, repeat), boxes_by_cell[offsets]


def box_transforms(boxes: np.ndarray) -> np.ndarray:
    """[x, y, z, l, w, h, yaw] (B, 7) -> scaled-cube transforms (B, 4, 4) in the boxes' frame."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    cos, sin = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    out = np.zeros((len(boxes), 4, 4))
    out[:, 0, 0], out[:, 0, 1] = cos * boxes[:, 3], -sin * boxes[:, 4]
    out[:, 1, 0], out[:, 1, 1] = sin * boxes[:, 3], cos * boxes[:, 4]
    out[:, 2, 2] = boxes[:, 5]
    out[:, :3, 3] = boxes[:, :3]
    out[:, 3, 3] = 1.0
    return out
