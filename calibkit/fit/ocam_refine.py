"""Joint least-squares refinement of an OCam model and all board poses (spec §2.8, §2.9).

Stage 1 minimises a root-free angular residual (cross product of the pixel's ray and the board point's direction),
stage 2 the pixel reprojection error with the exact projection solved by Newton from the observed radius.  Both
use a robust loss and ``x_scale='jac'``.  Native OCam frame throughout; parameters: xc, yc, c, d, e, a0, a2..aN, then per view a
rotation vector and translation.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.models.ocam import OCam, polynomial, polynomial_derivative

INTRINSIC_NAMES = ("xc", "yc", "c", "d", "e")


@dataclasses.dataclass
class OCamFit:
    camera: OCam
    rotations: list  # board -> native camera frame, (3, 3) each
    translations: list  # (3,) each, metres
    rms_px: float
    per_view_rms_px: np.ndarray
    parameter_names: list
    parameter_std: np.ndarray
    correlation: np.ndarray
    sigma0_px: float
    converged: bool = True  # the pixel-residual stage met a tolerance (not just the evaluation limit)


RADIUS_UNIT = 500.0  # px: polynomial coefficients are optimised as a_i * RADIUS_UNIT^i, all of similar size


def _unpack(vector, order, views):
    xc, yc, c, d, e = vector[:5]
    ss = np.zeros(order + 1)
    ss[0] = vector[5]
    ss[2:] = vector[6:5 + order] / RADIUS_UNIT ** np.arange(2, order + 1)
    poses = vector[5 + order:].reshape(views, 6)
    return xc, yc, c, d, e, ss, poses


def _sensor(xc, yc, c, d, e, pixels):
    """Native sensor coordinates of (u = column, v = row) pixels, shape (..., 2)."""
    row, col = pixels[..., 1] - xc, pixels[..., 0] - yc
    det = c - d * e
    return (row - d * col) / det, (-e * row + c * col) / det


def _board_in_camera(poses, board):
    rotations = Rotation.from_rotvec(poses[:, :3]).as_matrix()  # (V, 3, 3)
    return np.einsum("vij,mj->vmi", rotations, board) + poses[:, None, 3:]  # (V, M, 3)


def _angular_residuals(vector, order, board, pixels, scale):
    xc, yc, c, d, e, ss, poses = _unpack(vector, order, len(pixels))
    x, y = _sensor(xc, yc, c, d, e, pixels)
    z = polynomial(ss, np.hypot(x, y))
    rays = np.stack([x, y, z], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    points = _board_in_camera(poses, board)
    points /= np.linalg.norm(points, axis=-1, keepdims=True)
    return (np.cross(rays, points) * scale).ravel()


def _project(vector, order, board, pixels):
    """Exact projection of every board point, Newton on the incidence angle from the observed radius."""
    xc, yc, c, d, e, ss, poses = _unpack(vector, order, len(pixels))
    points = _board_in_camera(poses, board)
    n = np.hypot(points[..., 0], points[..., 1])
    target = np.arctan2(n, -points[..., 2])
    x_obs, y_obs = _sensor(xc, yc, c, d, e, pixels)
    rho = np.hypot(x_obs, y_obs)
    for _ in range(30):  # iterate to convergence so that the residual is a smooth function of the parameters
        f = polynomial(ss, rho)
        slope = (rho * polynomial_derivative(ss, rho) - f) / (rho * rho + f * f)
        step = (np.arctan2(rho, -f) - target) / slope
        rho = np.maximum(rho - step, 0.0)
        if np.max(np.abs(step)) < 1e-12 * max(1.0, float(np.max(rho))):
            break
    safe = np.where(n > 0, n, 1.0)
    x, y = rho * points[..., 0] / safe, rho * points[..., 1] / safe
    return np.stack([e * x + y + yc, c * x + d * y + xc], axis=-1)  # (u, v)


def _pixel_residuals(vector, order, board, pixels):
    return (_project(vector, order, board, pixels) - pixels).ravel()


def refine_ocam(initial: OCam, rotations, translations, board: np.ndarray, pixels: np.ndarray,
                order: int = 4, loss: str = "huber", fix_affine: bool = False) -> OCamFit:
    """Refine ``initial`` and the poses on corners ``pixels`` (V, M, 2) of ``board`` points (M, 3)."""
    views, points = pixels.shape[:2]
    poses = np.concatenate([np.concatenate([Rotation.from_matrix(r).as_rotvec(), t])
                            for r, t in zip(rotations, translations)])
    scaled = np.asarray(initial.ss[2:order + 1]) * RADIUS_UNIT ** np.arange(2, order + 1)
    vector = np.concatenate([[initial.xc, initial.yc, initial.c, initial.d, initial.e, initial.ss[0]], scaled, poses])
    intrinsic_count = 5 + order
    scale = -initial.ss[0]
    lower = np.full(vector.size, -np.inf)
    upper = np.full(vector.size, np.inf)
    upper[5] = -1e-6  # a0 < 0
    if fix_affine:
        lower[2:5], upper[2:5] = vector[2:5] - 1e-12, vector[2:5] + 1e-12
    angular = least_squares(_angular_residuals, vector, x_scale="jac", loss=loss, f_scale=1.0,
                            bounds=(lower, upper), tr_solver="exact", args=(order, board, pixels, scale))
    pixel = least_squares(_pixel_residuals, angular.x, x_scale="jac", loss=loss, f_scale=1.0,
                          bounds=(lower, upper), tr_solver="exact", args=(order, board, pixels))
    xc, yc, c, d, e, ss, fitted_poses = _unpack(pixel.x, order, views)
    camera = OCam(ss=tuple(ss), invpol=(), xc=xc, yc=yc, c=c, d=d, e=e, width=initial.width,
                  height=initial.height)
    residual = _pixel_residuals(pixel.x, order, board, pixels).reshape(views, points, 2)
    squared = np.sum(residual ** 2, axis=-1)
    dof = max(residual.size - pixel.x.size, 1)
    sigma0 = float(np.sqrt(np.sum(residual ** 2) / dof))
    jacobian = pixel.jac.toarray() if hasattr(pixel.jac, "toarray") else pixel.jac
    covariance = np.linalg.pinv(jacobian.T @ jacobian) * sigma0 ** 2
    std = np.sqrt(np.clip(np.diag(covariance), 0, None))
    intrinsic_std = np.where(std[:intrinsic_count] > 0, std[:intrinsic_count], np.nan)
    correlation = covariance[:intrinsic_count, :intrinsic_count] / np.outer(intrinsic_std, intrinsic_std)
    std[6:intrinsic_count] /= RADIUS_UNIT ** np.arange(2, order + 1)  # back to the units of ss
    names = list(INTRINSIC_NAMES) + ["a0"] + [f"a{i}" for i in range(2, order + 1)]
    return OCamFit(camera=camera, rotations=list(Rotation.from_rotvec(fitted_poses[:, :3]).as_matrix()),
                   translations=list(fitted_poses[:, 3:]), rms_px=float(np.sqrt(np.mean(squared))),
                   per_view_rms_px=np.sqrt(np.mean(squared, axis=1)), parameter_names=names,
                   parameter_std=std[:intrinsic_count], correlation=correlation, sigma0_px=sigma0,
                   converged=bool(pixel.status > 0))
