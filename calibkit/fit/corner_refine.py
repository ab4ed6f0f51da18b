"""Model-based sub-pixel refinement of checkerboard corners on locally rectified neighbourhoods.

``cv2.cornerSubPix`` assumes straight edges and a window free of other edges; on small, strongly curved fisheye
squares it is biased by several hundredths of a pixel.  Here each corner's neighbourhood is mapped through a camera
model onto the tangent plane of the corner's ray (where the board's edges are straight), scaled back to image
pixels by the model's local Jacobian, and a blurred saddle ``a + b * erf(d1 / (sqrt 2 s)) * erf(d2 / (sqrt 2 s))``
(``d1``, ``d2``: signed distances to the two grid lines through the corner) is fitted to the pixels by one
Levenberg-Marquardt run per corner, all corners batched (:func:`fit_saddles`).  The fitted crossing is mapped back
through the same model, so an error of the model cancels to first order.  The window reaches to just before the
neighbouring grid lines.
"""
from __future__ import annotations

import numpy as np
from scipy.special import erf

MAX_RADIUS = 10  # px, largest window radius
EDGE_MARGIN = 1.5  # px kept clear of the neighbouring (parallel) grid lines
MIN_RADIUS = 2.0  # px
MAX_SHIFT = 1.0  # px: a refinement that moves a corner further is rejected (the previous position is kept)
PARAMETERS = 7  # crossing (2), line angles (2), offset, amplitude, log blur
MIN_PIXELS = PARAMETERS + 2  # a corner with fewer usable window pixels keeps its position
LOSS_SCALE = 10.0  # grey levels: residuals beyond count less (soft L1)
MAX_ITERATIONS = 50
STEP_TOLERANCE = 1e-10
COST_TOLERANCE = 1e-8
_OFFSETS = np.stack(np.meshgrid(np.arange(-MAX_RADIUS, MAX_RADIUS + 1), np.arange(-MAX_RADIUS, MAX_RADIUS + 1)),
                    -1).reshape(-1, 2)
_OFFSETS = _OFFSETS[np.hypot(_OFFSETS[:, 0], _OFFSETS[:, 1]) <= MAX_RADIUS]  # (K, 2) integer disc


def tangent_frames(rays: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) whose columns are the tangent axes x, y and the unit ray itself (N, 3)."""
    helper = np.where(np.abs(rays[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    x = np.cross(helper, rays)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(rays, x), rays], -1)


def _tangent(frames: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """Gnomonic coordinates (N, K, 2) of rays (N, K, 3) in each corner's tangent plane (NaN behind it)."""
    local = np.einsum("nkj,nji->nki", rays, frames)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(local[..., 2:] > 1e-6, local[..., :2] / local[..., 2:], np.nan)


def _local_geometry(camera, corners: np.ndarray, pattern):
    """Tangent frames (M, 3, 3), Jacobians (M, 2, 2) image px per tangent unit, and grid-neighbour positions
    (M, 4, 2) in the rectified pixel frame (left, right, up, down; NaN where the board ends)."""
    rays, _ = camera.unproject(corners)
    frames = tangent_frames(rays)
    step = 1e-4
    shifted = np.stack([camera.project(rays + step * frames[:, :, k])[0] for k in (0, 1)], -1)  # (M, 2, 2)
    jacobian = (shifted - corners[:, :, None]) / step
    cols, rows = pattern
    index = np.arange(len(corners)).reshape(rows, cols)
    padded = np.pad(index, 1, constant_values=-1)
    neighbours = np.stack([padded[1:-1, :-2], padded[1:-1, 2:], padded[:-2, 1:-1], padded[2:, 1:-1]], -1)
    neighbours = neighbours.reshape(-1, 4)
    tangent = _tangent(frames, np.where(neighbours[..., None] >= 0, rays[neighbours], np.nan))
    return frames, jacobian, np.einsum("mij,mkj->mki", jacobian, tangent)


def _start(neighbours: np.ndarray):
    """Line angles (M, 2) along the pattern's x and y, and the window radius (M,) from the neighbouring lines."""
    along_x = np.where(np.isnan(neighbours[:, 1]), -neighbours[:, 0], neighbours[:, 1])
    along_y = np.where(np.isnan(neighbours[:, 3]), -neighbours[:, 2], neighbours[:, 3])
    angles = np.stack([np.arctan2(along_x[:, 1], along_x[:, 0]), np.arctan2(along_y[:, 1], along_y[:, 0])], 1)
    distances = []
    for axis, pair in ((angles[:, 1], (0, 1)), (angles[:, 0], (2, 3))):  # x-neighbours lie on lines parallel to y
        normal = np.stack([-np.sin(axis), np.cos(axis)], 1)
        distances += [np.abs(np.sum(neighbours[:, k] * normal, 1)) for k in pair]
    nearest = np.nanmin(np.stack(distances, 1), axis=1)
    return angles, np.clip(nearest - EDGE_MARGIN, MIN_RADIUS, MAX_RADIUS)


def _saddle(params: np.ndarray, points: np.ndarray, derivatives: bool = False):
    """Blurred saddle intensities (P,) at rectified points (P, 2) with per-point parameters (P, 7), and with
    ``derivatives`` also their partial derivatives (P, 7)."""
    offset = points - params[:, :2]
    width = np.sqrt(2.0) * np.exp(params[:, 6])
    sin, cos = np.sin(params[:, 2:4]), np.cos(params[:, 2:4])  # (P, 2): the two lines
    distance = cos * offset[:, 1:2] - sin * offset[:, 0:1]
    step = erf(distance / width[:, None])
    value = params[:, 4] + params[:, 5] * step[:, 0] * step[:, 1]
    if not derivatives:
        return value
    slope = 2.0 / np.sqrt(np.pi) * np.exp(-(distance / width[:, None]) ** 2) / width[:, None]  # d step / d distance
    other = params[:, 5:6] * step[:, ::-1] * slope  # d value / d distance, per line
    jacobian = np.empty((len(points), PARAMETERS))
    jacobian[:, 0] = np.sum(other * sin, 1)
    jacobian[:, 1] = -np.sum(other * cos, 1)
    jacobian[:, 2:4] = -other * (sin * offset[:, 1:2] + cos * offset[:, 0:1])
    jacobian[:, 4] = 1.0
    jacobian[:, 5] = step[:, 0] * step[:, 1]
    jacobian[:, 6] = -np.sum(other * distance, 1)
    return value, jacobian


def _normal_equations(params, owner, points, values, count):
    """Per corner: robust cost (N,), J^T W J (N, 7, 7) and J^T W r (N, 7) of the saddle residuals under the
    soft-L1 loss (IRLS weights ``1 / sqrt(1 + (r / LOSS_SCALE)^2)``)."""
    value, jacobian = _saddle(params[owner], points, derivatives=True)
    residual = value - values
    squared = (residual / LOSS_SCALE) ** 2
    cost = np.bincount(owner, 2 * LOSS_SCALE ** 2 * (np.sqrt(1 + squared) - 1), count)
    weighted = jacobian / np.sqrt(1 + squared)[:, None]
    starts = np.searchsorted(owner, np.arange(count))
    present = np.bincount(owner, minlength=count) > 0
    normal = np.zeros((count, PARAMETERS, PARAMETERS))
    gradient = np.zeros((count, PARAMETERS))
    normal[present] = np.add.reduceat(weighted[:, :, None] * jacobian[:, None, :], starts[present])
    gradient[present] = np.add.reduceat(weighted * residual[:, None], starts[present])
    return cost, normal, gradient


def fit_saddles(start: np.ndarray, owner: np.ndarray, points: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Saddle parameters (N, 7) fitted from ``start`` (N, 7) to the grey ``values`` (P,) at rectified ``points``
    (P, 2) of corner ``owner`` (P,) (sorted): one Levenberg-Marquardt run per corner, all corners at once (the
    corners do not interact), robust soft-L1 loss of scale ``LOSS_SCALE`` grey levels; a corner stops when a step
    lowers its cost by less than ``COST_TOLERANCE`` relative or moves its parameters by less than
    ``STEP_TOLERANCE`` relative."""
    params, count = start.copy(), len(start)
    damping = np.full(count, 1e-3)
    cost, normal, gradient = _normal_equations(params, owner, points, values, count)
    active = np.bincount(owner, minlength=count) > 0
    for _ in range(MAX_ITERATIONS):
        if not active.any():
            break
        system = normal[active].copy()
        diagonal = np.einsum("nii->ni", system)
        diagonal *= 1 + damping[active, None]
        diagonal += 1e-12
        step = np.zeros_like(params)
        step[active] = -np.linalg.solve(system, gradient[active][..., None])[..., 0]
        trial = params + step
        points_in = active[owner]
        trial_cost, trial_normal, trial_gradient = _normal_equations(trial, owner[points_in], points[points_in],
                                                                     values[points_in], count)
        better = active & (trial_cost < cost)
        converged = better & ((cost - trial_cost < COST_TOLERANCE * cost) | (
            np.max(np.abs(step), 1) < STEP_TOLERANCE * (1 + np.max(np.abs(params), 1))))
        params[better], cost[better] = trial[better], trial_cost[better]
        normal[better], gradient[better] = trial_normal[better], trial_gradient[better]
        damping = np.where(better, damping / 3, damping * 4)
        active &= ~converged & (damping < 1e10)
    return params


def window_radii(corners: np.ndarray, pattern, camera) -> np.ndarray:
    """The saddle window radius (M,) px of each corner of one view, a measure of its precision.

    A refined corner's error shrinks as its window grows (on renders 0.023 px RMS at 2-3 px radius, 0.009 px at
    8-10 px); the fit weights each corner's residual by the square root of its radius, normalised over all views
    (weights proportional to the radius over-weight the large windows: one lens of the 203° benchmark got worse)."""
    return _start(_local_geometry(camera, corners, pattern)[2])[1]


def refine_corners(image: np.ndarray, corners: np.ndarray, pattern, camera) -> np.ndarray:
    """Refined corners (M, 2) of one view: ``image`` (H, W) 8-bit grey, ``corners`` (M, 2) pixels in pattern order,
    ``camera`` the current model of the lens (any calibkit camera)."""
    frames, jacobian, neighbours = _local_geometry(camera, corners, pattern)
    angles, radius = _start(neighbours)
    height, width = image.shape
    pixels = np.round(corners)[:, None] + _OFFSETS  # (M, K, 2)
    rays, valid = camera.unproject(pixels.reshape(-1, 2))
    rectified = np.einsum("mij,mkj->mki", jacobian, _tangent(frames, rays.reshape(*pixels.shape[:2], 3)))
    inside = (valid.reshape(pixels.shape[:2]) & np.all(np.isfinite(rectified), -1)
              & (pixels[..., 0] >= 0) & (pixels[..., 0] < width) & (pixels[..., 1] >= 0) & (pixels[..., 1] < height)
              & (np.linalg.norm(pixels - corners[:, None], axis=-1) <= radius[:, None])
              & np.all(np.isfinite(angles), 1)[:, None])
    inside &= (inside.sum(1) >= MIN_PIXELS)[:, None]
    if not inside.any():
        return corners.copy()
    owner, sample = np.nonzero(inside)
    points = rectified[owner, sample]
    values = image[pixels[owner, sample, 1].astype(int), pixels[owner, sample, 0].astype(int)].astype(np.float64)
    start = np.zeros((len(corners), PARAMETERS))
    start[:, 2:4] = angles
    start[:, 6] = np.log(0.7)
    start[:, 4] = np.bincount(owner, values, len(corners)) / np.maximum(np.bincount(owner, minlength=len(corners)), 1)
    shape = _saddle(np.column_stack([start[owner, :4], np.zeros(len(owner)), np.ones(len(owner)), start[owner, 6:]]),
                    points)
    start[:, 5] = (np.bincount(owner, shape * (values - start[owner, 4]), len(corners))
                   / np.maximum(np.bincount(owner, shape * shape, len(corners)), 1e-9))
    fitted = fit_saddles(start, owner, points, values)
    crossing = fitted[:, :2]
    tangent = np.linalg.solve(jacobian, crossing[..., None])[..., 0]
    back, ok = camera.project(np.einsum("mij,mj->mi", frames, np.column_stack([tangent, np.ones(len(tangent))])))
    keep = (ok & np.all(np.isfinite(back), 1) & (np.linalg.norm(back - corners, axis=1) <= MAX_SHIFT)
            & inside.any(1))
    return np.where(keep[:, None], back, corners)
