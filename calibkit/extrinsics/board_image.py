"""The checkerboard in a camera image: corners (calibkit.fit.corners), their bearings and the board pose.

Detection runs first on a crop around the high-contrast region (fast on large fisheye frames), then on the whole
image with the camera model as the fallback's lens.  Board frame: calibkit.fit.corners.board_points.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.extrinsics.rigid import matrix
from calibkit.fit.corners import board_points, detect_corners
from calibkit.fit.pose import pose_from_rays

CROP_MARGIN_PX = 40
EDGE_MAGNITUDE = 200.0   # Sobel magnitude of a board edge (as calibkit.fit.corners' textured region)


@dataclass(frozen=True)
class BoardView:
    bearings: np.ndarray          # (M, 3) unit rays of the corners, camera frame, corner order
    camera_from_board: np.ndarray  # (4, 4) from the corners alone
    angle_rms_rad: float          # RMS angle between the bearings and the fitted pose's corners


def _contrast_box(gray: np.ndarray) -> tuple[slice, slice] | None:
    blurred = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.0)
    strong = np.hypot(cv2.Sobel(blurred, cv2.CV_32F, 1, 0), cv2.Sobel(blurred, cv2.CV_32F, 0, 1)) > EDGE_MAGNITUDE
    rows, cols = np.nonzero(strong)
    if len(rows) < 50:
        return None
    return (slice(max(rows.min() - CROP_MARGIN_PX, 0), rows.max() + CROP_MARGIN_PX + 1),
            slice(max(cols.min() - CROP_MARGIN_PX, 0), cols.max() + CROP_MARGIN_PX + 1))


def find_corners(gray: np.ndarray, camera, pattern) -> np.ndarray | str:
    """Corner pixels (M, 2) in an 8-bit grey image (H, W), or the reason (str) why the board was not found."""
    box = _contrast_box(gray)
    if box is not None:
        found = detect_corners(np.ascontiguousarray(gray[box]), pattern)
        if found.corners is not None:
            return found.corners + np.array([box[1].start, box[0].start], float)
    found = detect_corners(gray, pattern, camera)
    return found.corners if found.corners is not None else found.reason


def _angles(pose: np.ndarray, board: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Angles (M,) between bearings (M, 3) and the board corners (M, 3) placed by ``pose`` (4, 4)."""
    predicted = board @ pose[:3, :3].T + pose[:3, 3]
    return np.arctan2(np.linalg.norm(np.cross(bearings, predicted), axis=1), np.sum(bearings * predicted, 1))


def observe_board(camera, corners: np.ndarray, pattern, square: float) -> BoardView | str:
    """Board pose from corner pixels (M, 2): plane homography on bearings, then an angular refinement (no
    projection needed, so any model and rays beyond 90 deg)."""
    bearings, valid = camera.unproject(corners)
    if not np.all(valid):
        return "corners outside the camera model's valid region"
    board = board_points(pattern, square)
    start = pose_from_rays(board[:, :2], bearings)

    def residual(vector):
        predicted = board @ Rotation.from_rotvec(vector[:3]).as_matrix().T + vector[3:]
        return np.cross(bearings, predicted / np.linalg.norm(predicted, axis=1, keepdims=True)).ravel()

    vector = least_squares(residual, np.concatenate([Rotation.from_matrix(start[:3, :3]).as_rotvec(),
                                                     start[:3, 3]]), method="lm").x
    pose = matrix(Rotation.from_rotvec(vector[:3]).as_matrix(), vector[3:])
    return BoardView(bearings, pose, float(np.sqrt(np.mean(_angles(pose, board, bearings) ** 2))))
