"""Checkerboard inner-corner detection on strongly distorted fisheye images.

Corners are pixels (u = column, v = row), row-major over the inner corners with x along the pattern columns (the
order of ``converters.synth.board.board_points``).  Detection tries OpenCV's detectors from the cheapest to the
most thorough (``DETECTORS``: ``cv2.findChessboardCornersSB`` in accuracy mode, the same with
``CALIB_CB_EXHAUSTIVE``, then the classic quad-based ``cv2.findChessboardCorners``; docs/cameras.md §4.5) on the
image, and only then on one perspective patch rectified towards the textured region with an approximate lens model
and mapped back; all end with ``cv2.cornerSubPix`` in the original image with a window sized to the local spacing.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

import calibkit
from calibkit.fit.corner_refine import tangent_frames

SB_FLAGS = cv2.CALIB_CB_ACCURACY
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
PATCH_SIZE = 480  # px, rectified patch side
MIN_SPACING_PX = 3.0  # closer neighbouring corners cannot be located reliably
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)


@dataclasses.dataclass(frozen=True)
class Detection:
    corners: np.ndarray | None  # (rows * cols, 2) pixels, None when rejected
    method: str  # name in DETECTORS, "rectified" or "" when rejected
    reason: str  # why the view was rejected; "" when accepted
    image: np.ndarray | None = None  # (H, W) the grey lens image the board was found in, kept for refinement


def board_points(pattern, square: float) -> np.ndarray:
    """Inner corners (rows * cols, 3) of a ``pattern`` = (cols, rows) board in metres, z = 0, in corner order."""
    cols, rows = pattern
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * square, j.ravel() * square, np.zeros(rows * cols)], 1)


def _grid(corners: np.ndarray, pattern) -> np.ndarray:
    cols, rows = pattern
    return corners.reshape(rows, cols, 2)


def _spacing(corners: np.ndarray, pattern) -> float:
    """Smallest distance between neighbouring corners of the grid, px."""
    grid = _grid(corners, pattern)
    return float(min(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
                     np.linalg.norm(np.diff(grid, axis=1), axis=-1).min()))


def _refine(gray: np.ndarray, corners: np.ndarray, pattern) -> np.ndarray:
    half = int(np.clip(0.45 * _spacing(corners, pattern), 2, 10))
    start = corners.astype(np.float32).reshape(-1, 1, 2).copy()
    return cv2.cornerSubPix(gray, start, (half, half), (-1, -1), SUBPIX_CRITERIA).reshape(-1, 2).astype(np.float64)


def _mean_grey(gray: np.ndarray, quad: np.ndarray) -> float:
    """Mean grey level inside the quadrilateral ``quad`` (4, 2) shrunk towards its centre."""
    centre = quad.mean(0)
    inner = centre + 0.5 * (quad - centre)
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(inner[[0, 1, 3, 2]] * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    if not mask.any():
        u, v = np.clip(np.round(centre).astype(int), 0, np.array(gray.shape[::-1]) - 1)
        return float(gray[v, u])
    return float(gray[mask.astype(bool)].mean())


def canonical_order(gray: np.ndarray, corners: np.ndarray, pattern) -> np.ndarray:
    """Reverse ``corners`` when needed so that the square between corners (0,0)-(1,1) is dark.

    For a board with ``cols + rows`` odd this fixes the 180° ambiguity of OpenCV's order; otherwise the board is
    symmetric under that rotation and both orders are equally valid.
    """
    grid = _grid(corners, pattern)
    first = _mean_grey(gray, np.array([grid[0, 0], grid[0, 1], grid[1, 0], grid[1, 1]]))
    second = _mean_grey(gray, np.array([grid[0, 1], grid[0, 2], grid[1, 1], grid[1, 2]]))
    return corners[::-1].copy() if first > second else corners


def check_grid(corners: np.ndarray, pattern) -> str:
    """Why the corner grid is unusable ("" when it is fine): folded cells or corners too close together."""
    if not np.all(np.isfinite(corners)):
        return "non-finite corner positions"
    if _spacing(corners, pattern) < MIN_SPACING_PX:
        return f"board too small (neighbouring corners closer than {MIN_SPACING_PX:g} px)"
    grid = _grid(corners, pattern)
    a, b = grid[1:, :-1] - grid[:-1, :-1], grid[:-1, 1:] - grid[:-1, :-1]
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    if not (np.all(cross > 0) or np.all(cross < 0)):
        return "ambiguous corner grid (cells change orientation)"
    return ""


def _outside(gray: np.ndarray, corners: np.ndarray) -> str:
    """Why the corners are unusable because some lie outside the image ("" when all are inside): a board mapped
    back from the rectified patch can reach past the image edge."""
    height, width = gray.shape
    if np.all((corners >= 0) & (corners <= [width - 1, height - 1])):
        return ""
    return "board reaches outside the image"


def _sb(gray, pattern):
    return cv2.findChessboardCornersSB(gray, tuple(pattern), flags=SB_FLAGS)


def _sb_exhaustive(gray, pattern):
    return cv2.findChessboardCornersSB(gray, tuple(pattern), flags=SB_FLAGS | cv2.CALIB_CB_EXHAUSTIVE)


def _classic(gray, pattern):
    return cv2.findChessboardCorners(gray, tuple(pattern), flags=CLASSIC_FLAGS)


# (method name, detector (grey, pattern) -> (found, corners)), tried in this order until one finds the board.
DETECTORS = (("sb", _sb), ("sb-exhaustive", _sb_exhaustive), ("classic", _classic))
PATCH_DETECTORS = DETECTORS[:2]  # on the rectified patch the classic detector costs most and found nothing more


def find_board(gray: np.ndarray, pattern, detectors=DETECTORS) -> tuple[np.ndarray | None, str]:
    """Unrefined corners (rows * cols, 2) of the first of ``detectors`` that finds the whole board, and its name;
    (None, "") when none does."""
    for name, detector in detectors:
        found, corners = detector(gray, pattern)
        if found:
            return corners.reshape(-1, 2).astype(np.float64), name
    return None, ""


def _textured_direction(gray: np.ndarray, approx: calibkit.OCam):
    """Mean ray and angular radius (rad) of the high-contrast region, or None when the image has none."""
    valid = cv2.erode((gray > 0).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    blurred = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.0)
    magnitude = np.hypot(cv2.Sobel(blurred, cv2.CV_32F, 1, 0), cv2.Sobel(blurred, cv2.CV_32F, 0, 1))
    strong = valid & (magnitude > 200.0)
    if strong.sum() < 50:
        return None
    rows, cols = np.nonzero(strong)
    rays, ok = approx.unproject(np.stack([cols, rows], 1).astype(np.float64))
    rays = rays[ok]
    if len(rays) < 50:
        return None
    mean = rays.mean(0)
    mean /= np.linalg.norm(mean)
    radius = float(np.percentile(np.arccos(np.clip(rays @ mean, -1, 1)), 99))
    return mean, radius


def _patch_camera(direction: np.ndarray, half_fov: float):
    """Rotation (columns = patch x, y, z in the camera frame) and focal length of a perspective patch."""
    return tangent_frames(direction[None])[0], (PATCH_SIZE / 2) / np.tan(half_fov)


def detect_rectified(gray: np.ndarray, pattern, approx: calibkit.OCam):
    """Corners found on one perspective patch towards the textured region, mapped back through ``approx``."""
    found = _textured_direction(gray, approx)
    if found is None:
        return None
    direction, radius = found
    half_fov = float(np.clip(radius * 1.3, np.radians(15), np.radians(60)))
    rotation, focal = _patch_camera(direction, half_fov)
    centre = (PATCH_SIZE - 1) / 2
    j, i = np.mgrid[0:PATCH_SIZE, 0:PATCH_SIZE].astype(np.float64)
    local = np.stack([(i - centre) / focal, (j - centre) / focal, np.ones_like(i)], -1)
    uv, valid = approx.project(local @ rotation.T)
    maps = np.where(valid[..., None], uv, -1.0).astype(np.float32)
    patch = cv2.remap(gray, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderValue=0)
    corners, _ = find_board(patch, pattern, PATCH_DETECTORS)
    if corners is None:
        return None
    local = np.concatenate([(corners - centre) / focal, np.ones((len(corners), 1))], 1)
    back, valid = approx.project(local @ rotation.T)
    return back if np.all(valid) else None


def detect_corners(gray: np.ndarray, pattern, approx: calibkit.OCam | None = None) -> Detection:
    """Detect the ``pattern`` = (cols, rows) inner corners in the 8-bit grey image ``gray`` (H, W).

    ``approx`` is a rough model of the lens (e.g. an equidistant one of the nominal field of view) used only to
    rectify the fallback patch; the final corners are always refined in ``gray`` itself.
    """
    corners, method = find_board(gray, pattern)
    if corners is None and approx is not None:
        corners, method = detect_rectified(gray, pattern, approx), "rectified"
    if corners is None:
        return Detection(None, "", f"no complete {pattern[0]}x{pattern[1]} board found")
    reason = check_grid(corners, pattern) or _outside(gray, corners)
    if reason:
        return Detection(None, "", reason)
    corners = _refine(gray, corners, pattern)
    reason = check_grid(corners, pattern) or _outside(gray, corners)
    if reason:
        return Detection(None, "", reason)
    return Detection(canonical_order(gray, corners, pattern), method, "")
