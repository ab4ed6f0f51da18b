"""3-D boxes ``(x, y, z, l, w, h, yaw, ...)`` (z = centre, yaw about z from the x axis) as corners, and their edges
as a camera draws them: sampled along each edge and projected through the camera's true model, so that a fisheye's
curved edges are drawn as curves."""
from __future__ import annotations

import numpy as np

# nuScenes Box.corners: x = l/2 [1,1,1,1,-1,-1,-1,-1], y = w/2 [1,-1,-1,1,1,-1,-1,1], z = h/2 [1,1,-1,-1,1,1,-1,-1]
_SIGNS = np.array([[1, 1, 1, 1, -1, -1, -1, -1], [1, -1, -1, 1, 1, -1, -1, 1], [1, 1, -1, -1, 1, 1, -1, -1]]).T
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
EDGE_SAMPLES = 16


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """``(..., >=7)`` -> ``(..., 8, 3)``; corners 0-3 are the front face (+l/2), 0, 1, 4, 5 the top."""
    boxes = np.asarray(boxes, dtype=np.float64)
    local = _SIGNS * boxes[..., None, 3:6] / 2
    c, s = np.cos(boxes[..., 6])[..., None], np.sin(boxes[..., 6])[..., None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y, local[..., 2]], -1) + boxes[..., None, :3]


def edge_points(corners: np.ndarray, samples: int = EDGE_SAMPLES) -> np.ndarray:
    """``(..., 8, 3)`` corners -> ``(..., 12, samples, 3)`` points spaced along the edges, both ends included."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    start, end = corners[..., [a for a, _ in EDGES], None, :], corners[..., [b for _, b in EDGES], None, :]
    return start + t * (end - start)


def edge_polylines(camera, camera_from_frame: np.ndarray, box: np.ndarray, offset=(0.0, 0.0),
                   samples: int = EDGE_SAMPLES) -> list[np.ndarray]:
    """Image polylines ``(n, 2)`` of one box ``(>=7,)`` given in a frame with ``camera_from_frame`` ``(4, 4)``: each
    edge sampled at ``samples`` points and projected by ``camera`` (a calibkit model), one polyline per run of
    consecutive projectable points; pixels of an image whose origin sits at ``offset`` in the calibrated one."""
    points = edge_points(box_corners(box)) @ camera_from_frame[:3, :3].T + camera_from_frame[:3, 3]
    uv, valid = camera.project(points.reshape(-1, 3))
    uv = np.asarray(uv).reshape(len(EDGES), samples, 2) - np.asarray(offset, dtype=np.float64)
    valid = np.asarray(valid).reshape(len(EDGES), samples)
    lines = []
    for edge_uv, edge_valid in zip(uv, valid):
        breaks = np.flatnonzero(np.diff(edge_valid.astype(np.int8))) + 1
        for run_uv, run_valid in zip(np.split(edge_uv, breaks), np.split(edge_valid, breaks)):
            if run_valid[0] and len(run_uv) > 1:
                lines.append(run_uv)
    return lines
