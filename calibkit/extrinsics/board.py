"""Target-based extrinsics (``fit-extrinsics --method board``): checkerboard corners in the images and the board
plane in the LiDAR scans, many board poses and every camera of a rig in one fit, the LiDAR as the reference.

Per frame: corners and the board pose in each camera (board_image), the board's returns in the scan (board_plane).
Per camera: a closed-form start from >= 3 boards (normals by Kabsch, offsets by linear least squares) unless
``--init`` gives one.  Then one robust least-squares fit over all cameras and board poses (board_fit).  Reported:
standard deviations from the Jacobian and, per frame, the RMS (mm) of the LiDAR board returns against the plane
the camera alone observed (``plane_rms_mm``, the consistency figure) with its mean and the corner RMS.
"""
from __future__ import annotations

import cv2
import numpy as np

from calibkit.cli_support import UserError
from calibkit.extrinsics.board_fit import (Observation, joint_fit, normal_spread, plane_consistency, plane_start,
                                           symmetric_flip)
from calibkit.extrinsics.board_image import BoardView, find_corners, observe_board
from calibkit.extrinsics.board_plane import BoardPlane, find_board_plane
from calibkit.extrinsics.frames import read_image, read_scan
from calibkit.extrinsics.problem import ExtrinsicRequest, ExtrinsicResult
from calibkit.fit.corners import board_points

MIN_BOARDS = 3
MIN_SPREAD = np.sin(np.radians(3.0))   # smallest angular spread of the board normals
MAX_LIDAR_POINTS = 400                 # board returns per frame used in the fit (evenly spaced)
ANGLE_SIGMA_FLOOR = 1e-5               # rad
RANGE_SIGMA_FLOOR = 1e-3               # m


def _check_request(request: ExtrinsicRequest) -> None:
    if request.pattern is None or request.square is None or not request.square > 0:
        raise UserError("--pattern and --square: the board method needs the board's inner corners COLSxROWS and "
                        "a positive square size in metres")
    if not request.frames:
        raise UserError("--lidar and --images: the board method needs LiDAR scans paired with camera images")


def observe(request: ExtrinsicRequest):
    """Per frame: the board in the scan (BoardPlane or reason) and per camera a BoardView (or reason)."""
    planes, views = [], []
    for frame in request.frames:
        planes.append(find_board_plane(read_scan(frame.scan).points, request.pattern, request.square))
        row = []
        for camera, path in zip(request.cameras, frame.images):
            gray = cv2.cvtColor(read_image(path, camera.model), cv2.COLOR_BGR2GRAY)
            corners = find_corners(gray, camera.model, request.pattern)
            row.append(corners if isinstance(corners, str) else
                       observe_board(camera.model, corners, request.pattern, request.square))
        views.append(row)
    return planes, views


def _usable(request, planes, views, index):
    """Frame indices usable by camera ``index`` and the skipped frames with the reason."""
    used, skipped = [], []
    for f, frame in enumerate(request.frames):
        view = views[f][index]
        if isinstance(view, str):
            skipped.append(f"{frame.name} (image: {view})")
        elif isinstance(planes[f], str):
            skipped.append(f"{frame.name} (scan: {planes[f]})")
        else:
            used.append(f)
    return used, skipped


def start(camera, planes: list[BoardPlane], views: list[BoardView]) -> np.ndarray:
    """Checked closed-form (or ``--init``) start of one camera from its usable boards."""
    lidar_normals = np.stack([p.normal for p in planes])
    spread, direction = normal_spread(lidar_normals)
    if spread < MIN_SPREAD:
        raise UserError(f"{camera.file}: degenerate board poses: the {len(planes)} usable board normals spread only "
                        f"{np.degrees(np.arcsin(min(spread, 1.0))):.1f} deg about LiDAR direction "
                        f"{np.round(direction, 2).tolist()} (at least 3 deg needed), so the translation along the "
                        f"boards and the rotation about their common normal are undetermined; tilt the board more")
    if camera.initial is not None:
        return camera.initial
    camera_normals = np.stack([v.camera_from_board[:3, 2] for v in views])
    camera_offsets = np.array([v.camera_from_board[:3, 2] @ v.camera_from_board[:3, 3] for v in views])
    return plane_start(camera_normals, camera_offsets, lidar_normals, np.array([p.offset for p in planes]))


def _aligned(view: BoardView, start, reference, flip) -> Observation:
    """Reverse a symmetric board's corner order when it disagrees with the reference board pose (LiDAR frame)."""
    pose = np.linalg.inv(start) @ view.camera_from_board
    if flip is not None and reference is not None and pose[:3, 0] @ reference[:3, 0] < 0:
        return view.bearings[::-1], view.camera_from_board @ flip
    return view.bearings, view.camera_from_board


def solve(request: ExtrinsicRequest) -> list[ExtrinsicResult]:
    """One ``ExtrinsicResult`` per camera from a joint fit over every camera and board pose."""
    _check_request(request)
    return fit_observed(request, *observe(request))


def fit_observed(request: ExtrinsicRequest, planes, views) -> list[ExtrinsicResult]:
    """The fit from ``observe``'s boards: per-camera checks and starts, then the joint least squares."""
    usable, starts = [], []
    for index, camera in enumerate(request.cameras):
        used, skipped = _usable(request, planes, views, index)
        if len(used) < MIN_BOARDS:
            raise UserError(f"{camera.file}: {len(used)} usable board(s) found in {len(request.frames)} frames, at "
                            f"least {MIN_BOARDS} needed; skipped: {'; '.join(skipped) or 'none'}")
        usable.append((used, skipped))
        starts.append(start(camera, [planes[f] for f in used], [views[f][index] for f in used]))
    cols, rows = request.pattern
    flip = symmetric_flip(request.pattern, request.square) if (cols + rows) % 2 == 0 else None
    frames = sorted({f for used, _ in usable for f in used})
    observations, boards, angles = [], {}, []
    for f in frames:
        for index, (used, _) in enumerate(usable):
            if f not in used:
                continue
            bearings, pose = _aligned(views[f][index], starts[index], boards.get(f), flip)
            boards.setdefault(f, np.linalg.inv(starts[index]) @ pose)
            observations.append(Observation(index, frames.index(f), bearings, pose))
            angles.append(views[f][index].angle_rms_rad)
    lidar_points = [planes[f].points[np.linspace(0, len(planes[f].points) - 1,
                                                 min(MAX_LIDAR_POINTS, len(planes[f].points))).astype(int)]
                    for f in frames]
    angle_sigma = max(float(np.sqrt(np.mean(np.square(angles)))), ANGLE_SIGMA_FLOOR)
    range_sigma = max(float(np.median([planes[f].rms_m for f in frames])), RANGE_SIGMA_FLOOR)
    fit = joint_fit(np.stack(starts), np.stack([boards[f] for f in frames]), observations,
                    board_points(request.pattern, request.square), lidar_points, angle_sigma, range_sigma)
    return [_result(request, index, fit, observations, planes, frames, usable[index][1])
            for index in range(len(request.cameras))]


def _result(request, index, fit, observations, planes, frames, skipped) -> ExtrinsicResult:
    transform = fit.camera_from_lidar[index]
    per_frame, squared = [], []
    for number, observation in enumerate(observations):
        if observation.camera != index:
            continue
        f = frames[observation.frame]
        rms, mean = plane_consistency(transform, observation.camera_from_board, planes[f].points)
        squared.append(rms ** 2)
        per_frame.append({"frame": request.frames[f].name, "plane_rms_mm": 1e3 * rms, "plane_mean_mm": 1e3 * mean,
                          "range_rms_mm": 1e3 * float(fit.range_rms_m[observation.frame]),
                          "corner_rms_deg": float(np.degrees(fit.corner_rms_rad[number])),
                          "lidar_points": int(len(planes[f].points))})
    notes = [f"skipped {len(skipped)} frame(s): {'; '.join(skipped)}"] if skipped else []
    return ExtrinsicResult(transform, np.degrees(fit.std[index, :3]), fit.std[index, 3:],
                           1e3 * float(np.sqrt(np.mean(squared))), "mm", per_frame, notes)
