"""Board-based extrinsics over shaped arrays: the closed-form plane start and the joint least-squares fit.

Unknowns of the joint fit: every camera's ``T_camera<-lidar`` and every board's pose ``T_lidar<-board`` (the
LiDAR is the reference frame).  Residuals, each divided by its noise level: corner bearings against the
predicted corner directions (two tangent components, radians) and the LiDAR board returns against their board's
plane, measured along the beam (the range error, metres; unbiased for range noise at oblique incidence).
Perturbations: ``R = exp([w]) R0`` (about the camera/LiDAR axes), ``t = t0 + dt``.  The Huber loss is applied by
iteratively reweighted least squares with MINPACK's Levenberg–Marquardt (``least_squares(method="lm")``), whose
QR needs no threaded BLAS (trf's SVD of the Jacobian stalls on a loaded machine); the Jacobian is by forward
differences in 12 residual evaluations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.extrinsics.rigid import matrix

HUBER_SCALE = 3.0        # in noise standard deviations
REWEIGHTING_PASSES = 1
MIN_INCIDENCE_COS = 0.2  # beams more grazing than this count as this
FD_STEP = 1e-7           # rad / m, forward differences


@dataclass(frozen=True)
class Observation:
    camera: int                    # index into the cameras
    frame: int                     # index into the boards/frames
    bearings: np.ndarray           # (M, 3) unit corner rays, corner order
    camera_from_board: np.ndarray  # (4, 4) from the corners alone


@dataclass(frozen=True)
class JointFit:
    camera_from_lidar: np.ndarray  # (K, 4, 4)
    lidar_from_board: np.ndarray   # (F, 4, 4)
    std: np.ndarray                # (K, 6) rotation (rad, camera axes) and translation (m) standard deviations
    corner_rms_rad: np.ndarray     # (O,) per observation
    range_rms_m: np.ndarray        # (F,) per board


def plane_start(camera_normals, camera_offsets, lidar_normals, lidar_offsets) -> np.ndarray:
    """Closed-form ``T_camera<-lidar`` (4, 4) from F >= 3 planes seen by both: normals (F, 3) and offsets (F,)
    with ``n . x = d``.  Rotation aligning the normals (Kabsch), translation from ``n_c . t = d_c - d_l``."""
    u, _, vt = np.linalg.svd(lidar_normals.T @ camera_normals)
    rotation = vt.T @ np.diag([1.0, 1.0, np.linalg.det(vt.T @ u.T)]) @ u.T
    translation = np.linalg.lstsq(camera_normals, camera_offsets - lidar_offsets, rcond=None)[0]
    return matrix(rotation, translation)


def normal_spread(normals: np.ndarray) -> tuple[float, np.ndarray]:
    """Smallest singular value of unit normals (F, 3) over sqrt(F) (about the sine of their angular spread in
    the weakest direction) and that direction (3,)."""
    _, singular, vt = np.linalg.svd(normals / np.sqrt(len(normals)), full_matrices=False)
    return float(singular[-1]), vt[-1]


def symmetric_flip(pattern, square) -> np.ndarray:
    """(4, 4) board-frame half turn about the pattern centre, which maps the corner grid onto itself reversed."""
    centre = np.array([(pattern[0] - 1) * square, (pattern[1] - 1) * square, 0.0])
    return matrix(np.diag([-1.0, -1.0, 1.0]), centre)


def _tangent_bases(bearings: np.ndarray) -> np.ndarray:
    """Two orthonormal vectors (..., 2, 3) perpendicular to each unit bearing (..., 3)."""
    helper = np.where(np.abs(bearings[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    first = np.cross(bearings, helper)
    first /= np.linalg.norm(first, axis=-1, keepdims=True)
    return np.stack([first, np.cross(bearings, first)], -2)


def _poses(vector: np.ndarray, rotations: np.ndarray, translations: np.ndarray):
    """Perturbed rotations (n, 3, 3) and translations (n, 3) from a flat (6 n,) vector."""
    delta = vector.reshape(-1, 6)
    return Rotation.from_rotvec(delta[:, :3]).as_matrix() @ rotations, translations + delta[:, 3:]


class _Problem:
    """Residuals and Jacobian sparsity of the joint fit."""

    def __init__(self, starts, boards, observations, board, lidar_points, angle_sigma, range_sigma):
        self.cams0, self.boards0 = starts, boards
        self.board = board
        self.obs_camera = np.array([o.camera for o in observations])
        self.obs_frame = np.array([o.frame for o in observations])
        self.bases = _tangent_bases(np.stack([o.bearings for o in observations]))      # (O, M, 2, 3)
        self.angle_sigma, self.range_sigma = angle_sigma, range_sigma
        self.points = np.concatenate(lidar_points)
        self.point_frame = np.repeat(np.arange(len(lidar_points)), [len(p) for p in lidar_points])
        self.rays = self.points / np.linalg.norm(self.points, axis=1, keepdims=True)
        self.cameras, self.frames = len(starts), len(boards)
        self.camera_rows, self.board_rows = self._rows()
        self.weights = 1.0   # Huber weights (square roots), per residual

    def split(self, x):
        cam_r, cam_t = _poses(x[:6 * self.cameras], self.cams0[:, :3, :3], self.cams0[:, :3, 3])
        board_r, board_t = _poses(x[6 * self.cameras:], self.boards0[:, :3, :3], self.boards0[:, :3, 3])
        return cam_r, cam_t, board_r, board_t

    def corner_residuals(self, x):
        cam_r, cam_t, board_r, board_t = self.split(x)
        in_lidar = np.einsum("oij,mj->omi", board_r[self.obs_frame], self.board) + board_t[self.obs_frame, None]
        in_camera = np.einsum("oij,omj->omi", cam_r[self.obs_camera], in_lidar) + cam_t[self.obs_camera, None]
        in_camera /= np.linalg.norm(in_camera, axis=-1, keepdims=True)
        return np.einsum("omkj,omj->omk", self.bases, in_camera) / self.angle_sigma        # (O, M, 2)

    def range_residuals(self, x):
        _, _, board_r, board_t = self.split(x)
        normal = board_r[self.point_frame, :, 2]
        distance = np.sum(normal * (self.points - board_t[self.point_frame]), 1)
        cosine = np.maximum(np.abs(np.sum(normal * self.rays, 1)), MIN_INCIDENCE_COS)
        return distance / cosine / self.range_sigma                                          # (P,)

    def raw(self, x):
        """Unweighted residuals (m,), in noise standard deviations."""
        return np.concatenate([self.corner_residuals(x).ravel(), self.range_residuals(x)])

    def __call__(self, x):
        return self.weights * self.raw(x)

    def _rows(self):
        """Residual rows (index arrays) that depend on each camera and on each board."""
        per_obs = 2 * len(self.board)
        corner_rows = np.arange(len(self.obs_camera) * per_obs).reshape(-1, per_obs)
        plane_rows = len(self.obs_camera) * per_obs + np.arange(len(self.points))
        cameras = [corner_rows[self.obs_camera == k].ravel() for k in range(self.cameras)]
        boards = [np.concatenate([corner_rows[self.obs_frame == f].ravel(), plane_rows[self.point_frame == f]])
                  for f in range(self.frames)]
        return cameras, boards

    def jacobian(self, x):
        """Forward-difference Jacobian (m, 6 (K + F)) in 12 evaluations: the same parameter of every camera (or
        of every board) is stepped at once, as no residual depends on two cameras or two boards."""
        base = self(x)
        jac = np.zeros((len(base), len(x)))
        for offset, rows in ((0, self.camera_rows), (6 * self.cameras, self.board_rows)):
            for dof in range(6):
                columns = offset + 6 * np.arange(len(rows)) + dof
                step = np.zeros_like(x)
                step[columns] = FD_STEP
                change = (self(x + step) - base) / FD_STEP
                for column, block in zip(columns, rows):
                    jac[block, column] = change[block]
        return jac


def joint_fit(starts, boards, observations, board, lidar_points, angle_sigma, range_sigma) -> JointFit:
    """Refine cameras ``starts`` (K, 4, 4) and board poses ``boards`` (F, 4, 4, LiDAR frame) on the corner
    bearings of ``observations`` (board corners ``board`` (M, 3)) and the board returns ``lidar_points``
    (F arrays (n_f, 3)); ``angle_sigma`` (rad) and ``range_sigma`` (m) are the noise levels."""
    problem = _Problem(np.asarray(starts), np.asarray(boards), observations, board, lidar_points,
                       angle_sigma, range_sigma)
    x = np.zeros(6 * (problem.cameras + problem.frames))
    for _ in range(REWEIGHTING_PASSES):  # Huber loss by iteratively reweighted least squares (MINPACK LM)
        result = least_squares(problem, x, jac=problem.jacobian, method="lm", x_scale="jac")
        x = result.x
        problem.weights = np.sqrt(np.minimum(1.0, HUBER_SCALE / np.maximum(np.abs(problem.raw(x)), 1e-12)))
    result = least_squares(problem, x, jac=problem.jacobian, method="lm", x_scale="jac")
    cam_r, cam_t, board_r, board_t = problem.split(result.x)
    jac = result.jac
    dof = max(len(result.fun) - len(result.x), 1)
    covariance = np.linalg.pinv(jac.T @ jac) * (np.sum(result.fun ** 2) / dof)
    std = np.sqrt(np.clip(np.diag(covariance)[:6 * problem.cameras], 0, None)).reshape(-1, 6)
    corners = problem.corner_residuals(result.x) * angle_sigma
    ranges = problem.range_residuals(result.x) * range_sigma
    range_rms = np.array([np.sqrt(np.mean(ranges[problem.point_frame == f] ** 2)) for f in range(problem.frames)])
    return JointFit(np.stack([matrix(r, t) for r, t in zip(cam_r, cam_t)]),
                    np.stack([matrix(r, t) for r, t in zip(board_r, board_t)]), std,
                    np.sqrt(np.mean(np.sum(corners ** 2, -1), -1)), range_rms)


def plane_consistency(camera_from_lidar, camera_from_board, points) -> tuple[float, float]:
    """RMS and mean (m) of the signed distances of LiDAR board returns ``points`` (n, 3), mapped into the camera
    by ``camera_from_lidar``, to the board plane the camera alone observed (``camera_from_board``)."""
    normal = camera_from_board[:3, 2]
    distance = (points @ camera_from_lidar[:3, :3].T + camera_from_lidar[:3, 3]) @ normal \
        - normal @ camera_from_board[:3, 3]
    return float(np.sqrt(np.mean(distance ** 2))), float(np.mean(distance))
