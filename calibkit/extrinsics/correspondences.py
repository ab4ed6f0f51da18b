"""Extrinsics from 2-D–3-D correspondences: a linear start on bearing vectors (no initial guess needed), then a
robust least-squares refinement of the angular error.

Bearings ``b_i`` (unit rays from ``camera.unproject``) and LiDAR points ``p_i`` satisfy ``b_i x (R p_i + t) = 0``;
the linear system in the twelve entries of ``[R | t]`` is solved by SVD, its sign fixed so that the points lie
along (not against) their rays, and ``R`` projected onto SO(3).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from calibkit.cli_support import UserError
from calibkit.errors import CalibrationError
from calibkit.extrinsics.problem import ExtrinsicRequest, ExtrinsicResult
from calibkit.extrinsics.rigid import from_vector, matrix, to_vector
from calibkit.io.strict_json import unique_keys

MIN_PAIRS = 6


@dataclasses.dataclass
class ExtrinsicFit:
    camera_from_lidar: np.ndarray  # (4, 4)
    rms_angle_deg: float
    rotation_std_deg: np.ndarray  # (3,) about the camera axes
    translation_std_m: np.ndarray  # (3,)
    per_pair_angle_deg: np.ndarray  # (N,)


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]_x`` of shape (N, 3, 3) for ``v`` (N, 3)."""
    zero = np.zeros(len(v))
    return np.stack([np.stack([zero, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], zero, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], zero], 1)], 1)


def linear_pose(bearings: np.ndarray, points: np.ndarray) -> np.ndarray:
    """4x4 ``T_camera<-lidar`` from bearings (N, 3) and points (N, 3) by the linear method (N >= 6)."""
    homogeneous = np.concatenate([points, np.ones((len(points), 1))], axis=1)  # (N, 4)
    # b x (M p) = [b]_x M p, linear in the row-major entries of M = [R | t]
    system = np.einsum("nij,nk->nijk", _skew(bearings), homogeneous).reshape(-1, 12)
    solution = np.linalg.svd(system)[2][-1].reshape(3, 4)
    if np.sum(np.einsum("ni,ni->n", bearings, homogeneous @ solution.T)) < 0:
        solution = -solution
    u, singular, vt = np.linalg.svd(solution[:, :3])
    rotation = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    return matrix(rotation, solution[:, 3] / np.mean(singular))


def _angular_residuals(vector, bearings, points):
    transform = from_vector(vector)
    predicted = points @ transform[:3, :3].T + transform[:3, 3]
    predicted /= np.linalg.norm(predicted, axis=1, keepdims=True)
    return np.cross(bearings, predicted).ravel()


def fit_correspondences(bearings: np.ndarray, points: np.ndarray, initial: np.ndarray | None = None,
                        loss: str = "huber", scale_rad: float = 2e-3) -> ExtrinsicFit:
    """Robust fit of ``T_camera<-lidar``; ``initial`` (4x4) is optional, the linear start is used otherwise."""
    bearings = np.asarray(bearings, dtype=float)
    points = np.asarray(points, dtype=float)
    if len(points) < MIN_PAIRS:
        raise CalibrationError(f"pairs: {len(points)} correspondences given, at least {MIN_PAIRS} are needed")
    centred = points - points.mean(axis=0)
    if np.linalg.svd(centred, compute_uv=False)[1] < 1e-3 * max(1.0, np.abs(centred).max()):
        raise CalibrationError("pairs: the LiDAR points are degenerate (all on one line)")
    start = initial if initial is not None else linear_pose(bearings, points)
    result = least_squares(_angular_residuals, to_vector(start), loss=loss, f_scale=scale_rad, x_scale="jac",
                           args=(bearings, points))
    transform = from_vector(result.x)
    predicted = points @ transform[:3, :3].T + transform[:3, 3]
    predicted /= np.linalg.norm(predicted, axis=1, keepdims=True)
    angle = np.degrees(np.arctan2(np.linalg.norm(np.cross(bearings, predicted), axis=1),
                                  np.sum(bearings * predicted, axis=1)))
    residual = _angular_residuals(result.x, bearings, points)
    # three cross-product components per pair but two constraints (the one along the bearing is ~0)
    sigma2 = np.sum(residual ** 2) / max(2 * len(points) - 6, 1)
    covariance = np.linalg.pinv(result.jac.T @ result.jac) * sigma2
    std = np.sqrt(np.clip(np.diag(covariance), 0, None))
    return ExtrinsicFit(transform, float(np.sqrt(np.mean(angle ** 2))), np.degrees(std[:3]), std[3:], angle)


def read_pairs(path: str):
    """``{"pairs": [{"pixel": [u, v], "lidar": [x, y, z]}, ...]}`` -> pixels (N, 2), points (N, 3)."""
    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"), object_pairs_hook=unique_keys)
    except FileNotFoundError:
        raise UserError(f"{path}: no such pairs file") from None
    except (OSError, UnicodeDecodeError, ValueError) as error:  # ValueError: invalid JSON or a repeated key
        raise UserError(f"{path}: not a readable JSON file ({error})") from None
    except RecursionError:
        raise UserError(f"{path}: not a readable JSON file (nested too deeply)") from None
    pairs = document.get("pairs") if isinstance(document, dict) else None
    if not isinstance(pairs, list):
        raise UserError(f"{path}: pairs: expected a list of {{'pixel': [u, v], 'lidar': [x, y, z]}}")
    pixels, points = [], []
    for index, pair in enumerate(pairs):
        try:
            pixel = [float(value) for value in pair["pixel"]]
            point = [float(value) for value in pair["lidar"]]
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{path}: pairs[{index}]: needs numeric 'pixel' [u, v] and 'lidar' [x, y, z]") from None
        if len(pixel) != 2 or len(point) != 3 or not np.all(np.isfinite(pixel + point)):
            raise UserError(f"{path}: pairs[{index}]: expected 2 pixel and 3 lidar finite numbers")
        pixels.append(pixel)
        points.append(point)
    return np.array(pixels).reshape(-1, 2), np.array(points).reshape(-1, 3)


def solve(request: ExtrinsicRequest) -> list[ExtrinsicResult]:
    """One fit per camera from its PAIRS.json (``--pairs``, in camera order)."""
    if len(request.pairs_files) != len(request.cameras):
        raise UserError(f"--pairs: the correspondences method needs one PAIRS.json per camera "
                        f"({len(request.cameras)} cameras, {len(request.pairs_files)} pairs files)")
    results = []
    for camera, pairs_file in zip(request.cameras, request.pairs_files):
        pixels, points = read_pairs(pairs_file)
        bearings, valid = camera.model.unproject(pixels)
        if not np.all(valid):
            bad = int(np.nonzero(~np.asarray(valid))[0][0])
            raise UserError(f"{pairs_file}: pairs[{bad}]: pixel {pixels[bad].tolist()} lies outside the camera model")
        try:
            fit = fit_correspondences(bearings, points, initial=camera.initial)
        except CalibrationError as error:
            raise UserError(f"{pairs_file}: {error}") from None
        per_pair = [{"frame": f"pair {i}", "angle_deg": float(a)} for i, a in enumerate(fit.per_pair_angle_deg)]
        results.append(ExtrinsicResult(fit.camera_from_lidar, fit.rotation_std_deg, fit.translation_std_m,
                                       fit.rms_angle_deg, "deg", per_pair))
    return results
