"""The checkerboard in a LiDAR scan: planes by RANSAC (open3d ``segment_plane``), split into connected patches on
an in-plane grid, the patch of the board's size kept.  Ground, walls and other large planes fail the size test.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy import ndimage

RANSAC_THRESHOLD_M = 0.05
MAX_PLANES = 8
MIN_BOARD_POINTS = 60
CELL_M = 0.08           # in-plane grid for connected patches
MAX_EXTENT_M = 60.0     # points farther along a plane are ignored by the patch search


@dataclass(frozen=True)
class BoardPlane:
    points: np.ndarray   # (n, 3) board returns, LiDAR frame
    normal: np.ndarray   # (3,) unit, pointing away from the LiDAR
    offset: float        # normal . p for points on the plane (> 0)
    rms_m: float         # RMS distance of the points to the plane


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane of points (n, 3): unit normal (3,) away from the origin and offset."""
    centroid = points.mean(0)
    normal = np.linalg.svd(points - centroid, full_matrices=False)[2][-1]
    if normal @ centroid < 0:
        normal = -normal
    return normal, float(normal @ centroid)


def _patches(points: np.ndarray, normal: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the connected patches of coplanar points (n, 3) on a ``CELL_M`` grid in their plane."""
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    uv = np.stack([points @ u, points @ np.cross(normal, u)], 1)
    near = np.all(np.abs(uv - np.median(uv, 0)) < MAX_EXTENT_M, 1)
    cells = np.floor((uv - uv[near].min(0)) / CELL_M).astype(int)
    cells[~near] = 0
    grid = np.zeros(cells[near].max(0) + 1, bool)
    grid[tuple(cells[near].T)] = True
    labels, count = ndimage.label(grid, structure=np.ones((3, 3)))
    point_label = np.where(near, labels[tuple(cells.T)], 0)
    order = np.argsort(point_label, kind="stable")
    bounds = np.searchsorted(point_label[order], np.arange(1, count + 2))
    return [order[bounds[i]:bounds[i + 1]] for i in range(count) if bounds[i + 1] - bounds[i] >= MIN_BOARD_POINTS]


def _board_sized(points: np.ndarray, pattern, square) -> bool:
    """In-plane extents (robust, by PCA) of a patch (n, 3) fit a board of the pattern plus a border."""
    cols, rows = pattern
    checkered = np.sort([(cols + 1) * square, (rows + 1) * square])
    spread = np.linalg.svd(points - points.mean(0), full_matrices=False)[2][:2]
    along = (points - points.mean(0)) @ spread.T
    extents = np.sort(np.percentile(along, 99, 0) - np.percentile(along, 1, 0))
    return bool(extents[0] >= 0.7 * checkered[0] and extents[1] >= 0.7 * checkered[1]
                and extents[1] <= 1.6 * np.hypot(*checkered))


def find_board_plane(points: np.ndarray, pattern, square: float) -> BoardPlane | str:
    """The board's returns among scan points (N, 3), or the reason (str) why no board-sized plane was found.

    Planes are peeled off by RANSAC in order of support; of the board-sized patches the largest is taken."""
    o3d.utility.random.seed(0)
    remaining = points
    best = None
    for _ in range(MAX_PLANES):
        if len(remaining) < MIN_BOARD_POINTS:
            break
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        _, inliers = cloud.segment_plane(RANSAC_THRESHOLD_M, 3, 500)
        inliers = np.asarray(inliers, dtype=int)
        if len(inliers) < MIN_BOARD_POINTS:
            break
        # open3d's RANSAC runs on several threads, so its sample (and inlier set) varies from run to run: refit the
        # plane to its inliers and take every point near that, which makes the selection reproducible
        normal, offset = fit_plane(remaining[inliers])
        inliers = np.nonzero(np.abs(remaining @ normal - offset) <= RANSAC_THRESHOLD_M)[0]
        plane_points = remaining[inliers]
        normal, _ = fit_plane(plane_points)
        for patch in _patches(plane_points, normal):
            if _board_sized(plane_points[patch], pattern, square) and (best is None or len(patch) > len(best)):
                best = plane_points[patch]
        keep = np.ones(len(remaining), bool)
        keep[inliers] = False
        remaining = remaining[keep]
    if best is None:
        return f"no board-sized plane among the {MAX_PLANES} largest planes of the scan"
    normal, offset = fit_plane(best)
    distance = best @ normal - offset
    sigma = 1.4826 * np.median(np.abs(distance))
    best = best[np.abs(distance) <= max(3 * sigma, 1e-3)]
    normal, offset = fit_plane(best)
    return BoardPlane(best, normal, offset, float(np.sqrt(np.mean((best @ normal - offset) ** 2))))
