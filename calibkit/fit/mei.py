"""MEI (unified) calibration from checkerboard corners, and ``cv2.omnidir.calibrate`` on the same corners.

Start (no guess needed, valid beyond 90°): an order-8 OCam fit, converted to MEI by fitting the intrinsics to map
its rays of the observed corners back onto them, once per start value of xi (xi, k1, k2 and gamma are strongly
coupled and have several basins); the best conversions are posed per view and refined by one joint
``least_squares`` over (xi, k1, k2, p1, p2, gamma1, gamma2, u0, v0) and every board pose with a robust loss
(residuals and analytic Jacobian from ``cv2.omnidir.projectPoints``).  Poses: ``camera_from_board`` (4, 4) in the
OpenCV camera frame.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.errors import CalibrationError
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.pose import pose_from_rays, refine_pose
from calibkit.models.mei import MEI

NAMES = ("xi", "k1", "k2", "p1", "p2", "gamma1", "gamma2", "u0", "v0")


@dataclasses.dataclass
class MEIFit:
    camera: MEI
    poses: np.ndarray  # (V, 4, 4) camera_from_board, OpenCV frame
    rms_px: float
    per_view_rms_px: np.ndarray  # (V,)
    residuals: np.ndarray  # (V, M, 2) fitted minus observed pixels
    parameter_names: list
    parameter_std: np.ndarray
    converged: bool


def _camera(vector, width, height) -> MEI:
    return MEI(*vector[:9], width=width, height=height)


# cv2.omnidir.projectPoints Jacobian columns: rvec 0-2, tvec 3-5, fx fy 6-7, skew 8, cx cy 9-10, xi 11, D 12-15.
_INTRINSIC_COLUMNS = [11, 12, 13, 14, 15, 6, 7, 9, 10]  # in the order of NAMES


def _residuals_and_jacobian(vector, board, pixels):
    """Pixel residuals (V * M * 2,) and their Jacobian from ``cv2.omnidir.projectPoints`` (analytic)."""
    xi, k1, k2, p1, p2, fx, fy, cx, cy = vector[:9]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    D = np.array([[k1, k2, p1, p2]])
    poses = vector[9:].reshape(-1, 6)
    views, points = pixels.shape[:2]
    residual = np.empty((views, points, 2))
    jacobian = np.zeros((views * points * 2, vector.size))
    objects = board.reshape(1, -1, 3)
    for view, pose in enumerate(poses):
        uv, block = cv2.omnidir.projectPoints(objects, pose[:3], pose[3:], K, float(xi), D)
        residual[view] = uv.reshape(-1, 2) - pixels[view]
        rows = slice(view * points * 2, (view + 1) * points * 2)
        jacobian[rows, :9] = block[:, _INTRINSIC_COLUMNS]
        jacobian[rows, 9 + 6 * view:15 + 6 * view] = block[:, :6]
    return residual.ravel(), jacobian


class _Cached:
    """Evaluate residual and Jacobian once per parameter vector (least_squares asks for them separately)."""

    def __init__(self, *args):
        self.args, self.x, self.value = args, None, None

    def _get(self, x):
        if self.x is None or not np.array_equal(x, self.x):
            self.x, self.value = x.copy(), _residuals_and_jacobian(x, *self.args)
        return self.value

    def residual(self, x):
        return self._get(x)[0]

    def jacobian(self, x):
        return self._get(x)[1]


START_XI = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
KEPT_STARTS = 2  # joint refinements run from the best ray-fitted starts
START_ORDER = 8  # OCam taylor order of the start: strong MEI distortion (k2 > 1) needs more than order 4


def _ray_fit(rays, pixels, xi, focal, centre):
    """MEI intrinsics (9,) fitted to map ``rays`` (N, 3) onto ``pixels`` (N, 2), from ``xi`` and an undistorted
    start: the OCam fit converted to MEI over the observed field of view.  Returns (cost, vector)."""
    objects = rays.reshape(1, -1, 3)

    def residual(p):
        xi_, k1, k2, p1, p2, fx, fy, cx, cy = p
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        uv, block = cv2.omnidir.projectPoints(objects, np.zeros(3), np.zeros(3), K, float(xi_),
                                              np.array([[k1, k2, p1, p2]]))
        return (uv.reshape(-1, 2) - pixels).ravel(), block[:, _INTRINSIC_COLUMNS]

    start = np.array([xi, 0.0, 0.0, 0.0, 0.0, focal, focal, centre[0], centre[1]])
    lower = np.full(9, -np.inf)
    lower[0] = 0.0
    result = least_squares(lambda p: residual(p)[0], start, jac=lambda p: residual(p)[1], x_scale="jac",
                           bounds=(lower, np.inf))
    return result.cost, result.x


def _start(board, pixels, intrinsics, width, height):
    """Parameter vector of ``intrinsics`` with each view posed for it; None if a corner is invalid."""
    mei = _camera(intrinsics, width, height)
    poses = []
    for view in pixels:
        rays, valid = mei.unproject(view)
        if not np.all(valid):
            return None
        pose, _ = refine_pose(mei, board, view, pose_from_rays(board[:, :2], rays))
        poses.append(np.concatenate([Rotation.from_matrix(pose[:3, :3]).as_rotvec(), pose[:3, 3]]))
    return np.concatenate([intrinsics, np.concatenate(poses)])


def fit_mei(board: np.ndarray, pixels: np.ndarray, width: int, height: int, loss: str = "huber") -> MEIFit:
    """Calibrate a MEI model (radial and tangential terms, no skew) from ``pixels`` (V, M, 2) of ``board`` (M, 3).

    xi, k1, k2 and gamma are strongly coupled, so the refinement starts from the best of several MEI models
    fitted to the rays of an OCam fit (one per start value of xi)."""
    ocam = fit_ocam(board, pixels, width, height, order=START_ORDER, loss=loss).camera
    observed = pixels.reshape(-1, 2)
    rays, _ = ocam.unproject(observed)
    centre, _ = ocam.project(np.array([0.0, 0.0, 1.0]))
    converted = sorted((_ray_fit(rays, observed, xi, (1.0 + xi) * abs(ocam.ss[0]), centre) for xi in START_XI),
                       key=lambda item: item[0])
    cached = _Cached(board, pixels)
    result = None
    for _, intrinsics in converted[:KEPT_STARTS]:
        vector = _start(board, pixels, intrinsics, width, height)
        if vector is None:
            continue
        candidate = least_squares(cached.residual, vector, jac=cached.jacobian, x_scale="jac", loss=loss,
                                  f_scale=1.0)
        if result is None or candidate.cost < result.cost:
            result = candidate
    if result is None:
        raise CalibrationError("MEI fit: no start model represents every corner (boards beyond 180°?)")
    residuals = result.fun.reshape(pixels.shape)
    camera = _camera(result.x, width, height)
    points = np.einsum("vij,mj->vmi", Rotation.from_rotvec(result.x[9:].reshape(-1, 6)[:, :3]).as_matrix(), board)
    _, valid = camera.project(points + result.x[9:].reshape(-1, 6)[:, None, 3:])
    if not np.all(valid):
        raise CalibrationError("MEI fit: some corners fall outside the fitted model's valid region")
    jacobian = result.jac
    dof = max(residuals.size - result.x.size, 1)
    covariance = np.linalg.pinv(jacobian.T @ jacobian) * np.sum(residuals ** 2) / dof
    squared = np.sum(residuals ** 2, axis=-1)
    matrices = np.tile(np.eye(4), (len(pixels), 1, 1))
    fitted = result.x[9:].reshape(-1, 6)
    matrices[:, :3, :3] = Rotation.from_rotvec(fitted[:, :3]).as_matrix()
    matrices[:, :3, 3] = fitted[:, 3:]
    return MEIFit(camera=camera, poses=matrices, rms_px=float(np.sqrt(squared.mean())),
                  per_view_rms_px=np.sqrt(squared.mean(1)), residuals=residuals, parameter_names=list(NAMES),
                  parameter_std=np.sqrt(np.clip(np.diag(covariance)[:9], 0, None)), converged=result.status > 0)


def omnidir_calibrate(board: np.ndarray, pixels: np.ndarray, width: int, height: int):
    """``cv2.omnidir.calibrate`` on the same corners: ``(camera, rms_px, used_view_indices)``; camera None when
    OpenCV fails (it cannot initialise on some wide-angle sets)."""
    objects = [board.reshape(1, -1, 3).astype(np.float64) for _ in pixels]
    images = [view.reshape(1, -1, 2).astype(np.float64) for view in pixels]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-10)
    try:
        rms, K, xi, D, _, _, idx = cv2.omnidir.calibrate(objects, images, (width, height), None, None, None,
                                                         cv2.omnidir.CALIB_FIX_SKEW, criteria)
    except cv2.error:
        return None, float("nan"), np.array([], dtype=int)
    D = np.ravel(D)
    camera = MEI(float(np.ravel(xi)[0]), D[0], D[1], D[2], D[3], K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                 width=width, height=height)
    return camera, float(rms), np.ravel(idx).astype(int) if idx is not None else np.arange(len(pixels))
