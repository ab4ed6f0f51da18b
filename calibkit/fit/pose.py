"""Board pose for a known camera, any model, rays beyond 90° included (held-out evaluation, rig transforms).

Frame: ``camera_from_board`` maps board points (X, Y, 0) into the OpenCV camera frame (x right, y down, z forward).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


def pose_from_rays(board_xy: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """(4, 4) ``camera_from_board`` from board points (M, 2) and their unit rays (M, 3): DLT of the plane
    homography on the cross-product constraint ``ray x (H [X, Y, 1]) = 0``, then the nearest rotation."""
    homogeneous = np.concatenate([board_xy, np.ones((len(board_xy), 1))], 1)  # (M, 3)
    rows = []
    for axis in range(3):  # row k of the cross product: r_{k+1} h_{k+2} - r_{k+2} h_{k+1}
        a, b = (axis + 1) % 3, (axis + 2) % 3
        row = np.zeros((len(rays), 9))
        row[:, 3 * b:3 * b + 3] = rays[:, a:a + 1] * homogeneous
        row[:, 3 * a:3 * a + 3] = -rays[:, b:b + 1] * homogeneous
        rows.append(row)
    h = np.linalg.svd(np.concatenate(rows))[2][-1].reshape(3, 3)  # rows of H = [r1 r2 t] (3 x 3)
    if np.sum(np.einsum("ij,mj->mi", h, homogeneous) * rays) < 0:
        h = -h
    scale = 2.0 / (np.linalg.norm(h[:, 0]) + np.linalg.norm(h[:, 1]))
    r1, r2, t = h[:, 0] * scale, h[:, 1] * scale, h[:, 2] * scale
    u, _, vt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], 1))
    pose = np.eye(4)
    pose[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    pose[:3, 3] = t
    return pose


def refine_pose(camera, board: np.ndarray, pixels: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-residual refinement of ``pose`` (4, 4) for ``camera``; returns the pose and residuals (M, 2)."""

    def residual(vector):
        points = board @ Rotation.from_rotvec(vector[:3]).as_matrix().T + vector[3:]
        uv, valid = camera.project(points)
        return np.where(valid[:, None], uv - pixels, 1e3).ravel()

    start = np.concatenate([Rotation.from_matrix(pose[:3, :3]).as_rotvec(), pose[:3, 3]])
    result = least_squares(residual, start, x_scale="jac", method="lm")
    refined = np.eye(4)
    refined[:3, :3] = Rotation.from_rotvec(result.x[:3]).as_matrix()
    refined[:3, 3] = result.x[3:]
    return refined, result.fun.reshape(-1, 2)


def held_out_rms(camera, board: np.ndarray, pixels: np.ndarray) -> float:
    """Pixel RMS over views ``pixels`` (V, M, 2) when only each view's pose is fitted for ``camera``."""
    squared = []
    for view in pixels:
        rays, valid = camera.unproject(view)
        if not np.all(valid):
            return float("inf")
        _, residual = refine_pose(camera, board, view, pose_from_rays(board[:, :2], rays))
        squared.append(np.sum(residual ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(squared))))
