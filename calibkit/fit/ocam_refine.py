"""Joint least-squares refinement of an OCam model and all board poses (docs/cameras.md §4.3, §4.4).

Stage 1 minimises a root-free angular residual (cross product of the pixel's ray and the board point's direction),
stage 2 the pixel reprojection error with the exact projection solved by Newton from the observed radius.  Both
use a robust loss, ``x_scale='jac'`` and a Jacobian that exploits the per-view pose blocks.

Gauge: a stretch ``k * A * R(phi)`` gives the same rays as ``A`` rolled by ``phi`` (``k`` is absorbed by the
polynomial), so any stretch equals a symmetric one up to a roll of every pose.  The stretch is therefore fitted
symmetric, ``d = e``, which leaves the problem free of that exact degeneracy.  Native OCam frame throughout;
parameters: xc, yc, c, d (= e), a0, a2..aN, then per view a rotation vector and translation.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.fit.jacobian import block_jacobian
from calibkit.models.ocam import OCam, polynomial, polynomial_derivative

INTRINSIC_NAMES = ("xc", "yc", "c", "d=e")
POSE_SIZE = 6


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
    xc, yc, c, d = vector[:4]
    ss = np.zeros(order + 1)
    ss[0] = vector[4]
    ss[2:] = vector[5:4 + order] / RADIUS_UNIT ** np.arange(2, order + 1)
    poses = vector[4 + order:].reshape(views, POSE_SIZE)
    return xc, yc, c, d, ss, poses


def _sensor(xc, yc, c, d, pixels):
    """Native sensor coordinates of (u = column, v = row) pixels under the stretch [[c, d], [d, 1]], (..., 2)."""
    row, col = pixels[..., 1] - xc, pixels[..., 0] - yc
    det = c - d * d
    return (row - d * col) / det, (-d * row + c * col) / det


def _board_in_camera(poses, board):
    rotations = Rotation.from_rotvec(poses[:, :3]).as_matrix()  # (V, 3, 3)
    return np.einsum("vij,mj->vmi", rotations, board) + poses[:, None, 3:]  # (V, M, 3)


def _angular_residuals(vector, order, board, pixels, scale):
    xc, yc, c, d, ss, poses = _unpack(vector, order, len(pixels))
    x, y = _sensor(xc, yc, c, d, pixels)
    z = polynomial(ss, np.hypot(x, y))
    rays = np.stack([x, y, z], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    points = _board_in_camera(poses, board)
    points /= np.linalg.norm(points, axis=-1, keepdims=True)
    return (np.cross(rays, points) * scale).ravel()


def _project(vector, order, board, pixels):
    """Exact projection of every board point, Newton on the incidence angle from the observed radius."""
    xc, yc, c, d, ss, poses = _unpack(vector, order, len(pixels))
    points = _board_in_camera(poses, board)
    n = np.hypot(points[..., 0], points[..., 1])
    target = np.arctan2(n, -points[..., 2])
    x_obs, y_obs = _sensor(xc, yc, c, d, pixels)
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
    return np.stack([d * x + y + yc, c * x + d * y + xc], axis=-1)  # (u, v)


def _pixel_residuals(vector, order, board, pixels):
    return (_project(vector, order, board, pixels) - pixels).ravel()


def _solve(residual, vector, shared, bounds, loss):
    """One robust trust-region least-squares run; the Jacobian comes from the per-view blocks (``shared + 6``
    residual evaluations each) and is solved densely (``tr_solver='exact'``), which converges in a few steps."""
    return least_squares(residual, vector, jac=lambda x: block_jacobian(residual, x, shared, POSE_SIZE).toarray(),
                         x_scale="jac", loss=loss, f_scale=1.0, bounds=bounds, tr_solver="exact")


def refine_ocam(initial: OCam, rotations, translations, board: np.ndarray, pixels: np.ndarray,
                order: int = 4, loss: str = "huber", weights=None) -> OCamFit:
    """Refine ``initial`` (whose stretch is taken symmetrised) and the poses on corners ``pixels`` (V, M, 2) of
    ``board`` points (M, 3), residuals weighted by ``weights`` (V, M) (default 1; 0 leaves a corner out); the
    reported RMS values are of the unweighted pixel residuals of the corners left in, the covariance is the
    weighted fit's."""
    views, points = pixels.shape[:2]
    weights = np.ones((views, points)) if weights is None else np.asarray(weights, dtype=float)
    pixel_weights, ray_weights = (np.repeat(weights[..., None], k, -1).ravel() for k in (2, 3))
    poses = np.concatenate([np.concatenate([Rotation.from_matrix(r).as_rotvec(), t])
                            for r, t in zip(rotations, translations)])
    scaled = np.asarray(initial.ss[2:order + 1]) * RADIUS_UNIT ** np.arange(2, order + 1)
    stretch = [initial.c, (initial.d + initial.e) / 2]
    vector = np.concatenate([[initial.xc, initial.yc, *stretch, initial.ss[0]], scaled, poses])
    shared = 4 + order
    lower = np.full(vector.size, -np.inf)
    upper = np.full(vector.size, np.inf)
    upper[4] = -1e-6  # a0 < 0
    bounds = (lower, upper)
    scale = -initial.ss[0]
    angular = _solve(lambda x: _angular_residuals(x, order, board, pixels, scale) * ray_weights, vector, shared,
                     bounds, loss)
    pixel = _solve(lambda x: _pixel_residuals(x, order, board, pixels) * pixel_weights, angular.x, shared, bounds,
                   loss)
    xc, yc, c, d, ss, fitted_poses = _unpack(pixel.x, order, views)
    camera = OCam(ss=tuple(ss), invpol=(), xc=xc, yc=yc, c=c, d=d, e=d, width=initial.width,
                  height=initial.height)
    residual = _pixel_residuals(pixel.x, order, board, pixels).reshape(views, points, 2)
    kept = weights > 0
    squared = np.sum(residual ** 2, axis=-1)
    dof = max(2 * int(kept.sum()) - pixel.x.size, 1)
    sigma0 = float(np.sqrt(np.sum(pixel.fun ** 2) / dof))
    covariance = np.linalg.pinv(pixel.jac.T @ pixel.jac) * sigma0 ** 2
    std = np.sqrt(np.clip(np.diag(covariance), 0, None))
    intrinsic_std = np.where(std[:shared] > 0, std[:shared], np.nan)
    correlation = covariance[:shared, :shared] / np.outer(intrinsic_std, intrinsic_std)
    std[5:shared] /= RADIUS_UNIT ** np.arange(2, order + 1)  # back to the units of ss
    names = list(INTRINSIC_NAMES) + ["a0"] + [f"a{i}" for i in range(2, order + 1)]
    return OCamFit(camera=camera, rotations=list(Rotation.from_rotvec(fitted_poses[:, :3]).as_matrix()),
                   translations=list(fitted_poses[:, 3:]), rms_px=float(np.sqrt(np.mean(squared[kept]))),
                   per_view_rms_px=np.sqrt(np.sum(squared * kept, 1) / np.maximum(kept.sum(1), 1)),
                   parameter_names=names,
                   parameter_std=std[:shared], correlation=correlation, sigma0_px=sigma0,
                   converged=bool(pixel.status > 0))
