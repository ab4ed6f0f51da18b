"""Checkerboard calibration images through any calibkit camera model, with exact ground truth.

Board frame: origin at the first inner corner, x along the pattern columns, y along the rows, z = board normal
(away from the printed side); inner corner (i, j) lies at (i * square, j * square, 0).  Camera frame: OpenCV.
Images are anti-aliased by supersampling the pixels that straddle a square edge, then blurred and noised.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import calibkit
import cv2
import numpy as np

from converters.synth.dur360bev import pack_dual_fisheye
from converters.synth.geometry import pose_matrix
from converters.synth.output import rounded, write_json, write_png

BLACK, WHITE, BACKGROUND = 25.0, 225.0, 120.0
MARGIN_SQUARES = 0.6           # white border around the checkered area
SUPERSAMPLES = 6               # per axis, for edge pixels
BLUR_SIGMA = 0.5               # px
NOISE_STD = 1.5                # grey levels


@dataclass(frozen=True)
class BoardView:
    image: np.ndarray          # (h, w) uint8
    camera_from_board: np.ndarray   # (4, 4)
    corners: np.ndarray        # (rows * cols, 2) pixel positions (NaN where not visible)
    visible: np.ndarray        # (rows * cols,) bool


def board_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    """Inner corners ``(rows * cols, 3)`` in the board frame, row-major (OpenCV corner order)."""
    cols, rows = pattern
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * square, j.ravel() * square, np.zeros(rows * cols)], 1)


def _board_value(bx, by, pattern):
    """Grey level at board coordinates in squares ``(...)``; NaN off the board."""
    cols, rows = pattern
    inside_checks = (bx >= -1) & (bx <= cols) & (by >= -1) & (by <= rows)
    on_board = (bx >= -1 - MARGIN_SQUARES) & (bx <= cols + MARGIN_SQUARES) & \
               (by >= -1 - MARGIN_SQUARES) & (by <= rows + MARGIN_SQUARES)
    dark = (np.floor(bx) + np.floor(by)) % 2 == 0
    value = np.where(inside_checks & dark, BLACK, WHITE)
    return np.where(on_board, value, np.nan)


def _board_coordinates(rays, camera_from_board, square):
    """Board coordinates in squares ``(..., 2)`` where rays ``(..., 3)`` meet the board plane (NaN: no hit)."""
    rotation, origin = camera_from_board[:3, :3], camera_from_board[:3, 3]
    normal = rotation[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = (origin @ normal) / (rays @ normal)
        points = distance[..., None] * rays - origin
    coordinates = points @ rotation[:, :2] / square
    return np.where((distance > 0)[..., None], coordinates, np.nan)


def render_board(camera, camera_from_board, pattern, square, rng, table=None, noise_std=NOISE_STD) -> BoardView:
    """One anti-aliased view of the board with sensor noise ``noise_std`` (grey levels); ``table`` is the camera's
    ray table (computed when omitted)."""
    table = table or calibkit.ray_table(camera)
    rays = np.where(table.valid[..., None], table.rays, np.nan).astype(np.float64)
    coords = _board_coordinates(rays, camera_from_board, square)
    value = _board_value(coords[..., 0], coords[..., 1], pattern)
    # Pixels whose footprint crosses a square edge or the board border get supersampled.
    with np.errstate(invalid="ignore"):
        footprint = np.nan_to_num(np.abs(np.stack(np.gradient(coords, axis=(0, 1)), 0)), nan=0.0).max(axis=(0, 3))
        fraction = np.abs(coords - np.round(coords))
        border = np.abs(np.abs(coords - np.array(pattern) / 2 + 0.5) - (np.array(pattern) / 2 + 0.5 + MARGIN_SQUARES))
        distance = np.nan_to_num(np.concatenate([fraction, border], -1), nan=np.inf).min(-1)
    near = distance < 1.5 * footprint
    rows, cols = np.nonzero(near & table.valid)
    offsets = (np.arange(SUPERSAMPLES) + 0.5) / SUPERSAMPLES - 0.5
    du, dv = np.meshgrid(offsets, offsets)
    uv = np.stack([cols[:, None] + du.ravel(), rows[:, None] + dv.ravel()], -1)
    sub_rays, sub_valid = camera.unproject(uv)
    sub = _board_coordinates(np.where(sub_valid[..., None], sub_rays, np.nan), camera_from_board, square)
    sub_value = _board_value(sub[..., 0], sub[..., 1], pattern)
    value[rows, cols] = np.nanmean(np.where(np.isnan(sub_value), BACKGROUND, sub_value), axis=1)
    grey = np.where(np.isnan(value), BACKGROUND, value)
    grey = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), BLUR_SIGMA)
    grey += rng.normal(0, noise_std, grey.shape).astype(np.float32)
    grey = np.where(table.valid, grey, 0.0)
    image = np.clip(np.round(grey), 0, 255).astype(np.uint8)

    corners_camera = board_points(pattern, square) @ camera_from_board[:3, :3].T + camera_from_board[:3, 3]
    corners, valid = camera.project(corners_camera)
    corners = np.asarray(corners, dtype=np.float64)
    facing = (camera_from_board[:3, 3] @ camera_from_board[:3, 2]) > 0
    inside = valid & np.all(np.isfinite(corners), 1) & (corners[:, 0] > 1) & (corners[:, 1] > 1) & \
        (corners[:, 0] < camera.width - 2) & (corners[:, 1] < camera.height - 2) & facing
    inside &= table.valid[np.clip(np.round(np.nan_to_num(corners[:, 1])).astype(int), 0, camera.height - 1),
                          np.clip(np.round(np.nan_to_num(corners[:, 0])).astype(int), 0, camera.width - 1)]
    corners[~inside] = np.nan
    return BoardView(image, camera_from_board, corners, inside)


def random_board_pose(camera, table, pattern, square, rng) -> np.ndarray:
    """A board pose seen by the camera: centre along a random valid pixel's ray, tilted up to 60 deg (oblique and
    partial views occur)."""
    cols, rows = pattern
    size = square * max(cols + 1, rows + 1)
    valid_rows, valid_cols = np.nonzero(table.valid)
    pick = rng.integers(len(valid_rows))
    ray = table.rays[valid_rows[pick], valid_cols[pick]].astype(np.float64)
    centre = ray * rng.uniform(1.2, 3.0) * size
    towards_camera = -centre / np.linalg.norm(centre)
    tilt_axis = np.cross(towards_camera, rng.normal(size=3))
    tilt_axis /= np.linalg.norm(tilt_axis)
    angle = np.radians(rng.uniform(0, 60))
    normal = cv2.Rodrigues(tilt_axis * angle)[0] @ -towards_camera     # board z points away from the camera
    x_axis = np.cross(rng.normal(size=3), normal)
    x_axis /= np.linalg.norm(x_axis)
    rotation = np.stack([x_axis, np.cross(normal, x_axis), normal], 1)
    board_centre = np.array([(cols - 1) / 2, (rows - 1) / 2, 0.0]) * square
    return pose_matrix(rotation, centre - rotation @ board_centre)


DUAL_FRONT_FROM_REAR = pose_matrix(np.diag([-1.0, 1.0, -1.0]), np.zeros(3))   # back-to-back lenses


def write_board_set(camera_file, out: Path, views: int, pattern: tuple[int, int], square: float, seed: int,
                    dual_fisheye: bool = False) -> None:
    """Write ``views`` board images (``view_%03d.png``) and ``synthetic_ground_truth.json`` into ``out``
    (for ``calibkit synth-board``).  With ``dual_fisheye`` each frame is a Dur360BEV-style 2H x H image of two
    back-to-back copies of the lens (right half = front lens, as Dur360BEV's CAM_FRONT), corners given in the
    stored frame."""
    camera = calibkit.load_camera(camera_file)
    table = calibkit.ray_table(camera)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xB0A2D]))
    records = []
    for index in range(views):
        pose = random_board_pose(camera, table, pattern, square, rng)
        lens = "front"
        if dual_fisheye and rng.random() < 0.5:
            lens = "rear"
        view = render_board(camera, pose, pattern, square, rng, table)
        name = f"view_{index:03d}.png"
        if dual_fisheye:
            other = render_board(camera, DUAL_FRONT_FROM_REAR @ pose, pattern, square, rng, table)
            front, rear = (view, other) if lens == "front" else (other, view)
            image = pack_dual_fisheye(rear.image, front.image)
            corners = {"front": dual_stored_pixels(front.corners, camera.height, "right"),
                       "rear": dual_stored_pixels(rear.corners, camera.height, "left")}
            write_png(out / name, np.repeat(image[..., None], 3, -1))
            records.append({"file": name, "front_from_board": rounded(front.camera_from_board, 9),
                            "corners": {k: _nullable(v) for k, v in corners.items()}})
        else:
            write_png(out / name, np.repeat(view.image[..., None], 3, -1))
            records.append({"file": name, "camera_from_board": rounded(view.camera_from_board, 9),
                            "corners": _nullable(view.corners)})
    write_json(out / "synthetic_ground_truth.json", {
        "camera": camera.to_dict(), "pattern": list(pattern), "square": square, "seed": seed,
        "dual_fisheye": dual_fisheye, "front_from_rear": rounded(DUAL_FRONT_FROM_REAR) if dual_fisheye else None,
        "corner_order": "row-major over the inner corners, x along the pattern columns", "views": records})


def dual_stored_pixels(corners, height, half):
    """Upright-lens pixels ``(N, 2)`` -> pixels of the stored dual-fisheye frame (halves rotated by +-90 deg)."""
    u, v = corners[:, 0], corners[:, 1]
    if half == "left":
        return np.stack([v, height - 1 - u], 1)
    return np.stack([height + (height - 1 - v), u], 1)


def _nullable(points):
    return [None if not np.all(np.isfinite(p)) else [round(float(p[0]), 6), round(float(p[1]), 6)] for p in points]
