"""Alignment overlays: LiDAR points, coloured by depth, drawn on the camera image through the true camera model."""
from __future__ import annotations

import cv2
import numpy as np
from matplotlib import colormaps

MAX_DEPTH_M = 40.0


def project_points(camera, camera_from_lidar: np.ndarray, points: np.ndarray):
    """Pixels ``(M, 2)`` and ranges ``(M,)`` of the LiDAR points ``(N, 3)`` that land inside the image."""
    in_camera = points @ camera_from_lidar[:3, :3].T + camera_from_lidar[:3, 3]
    pixels, valid = camera.project(in_camera)
    pixels = np.asarray(pixels)
    valid = np.asarray(valid) & np.all(np.isfinite(pixels), axis=1)
    inside = valid & (pixels[:, 0] >= -0.5) & (pixels[:, 1] >= -0.5) & \
        (pixels[:, 0] < camera.width - 0.5) & (pixels[:, 1] < camera.height - 0.5)
    return pixels[inside], np.linalg.norm(in_camera[inside], axis=1)


def draw_overlay(image: np.ndarray, camera, camera_from_lidar: np.ndarray, points: np.ndarray,
                 radius: int = 1, opacity: float = 0.55) -> np.ndarray:
    """``image`` ``(h, w, 3)`` BGR with the points blended in at ``opacity`` (near ones drawn over far ones, turbo
    map, so the board stays visible under them) and a range colour bar appended on the right: ``(h, w + bar, 3)``."""
    pixels, ranges = project_points(camera, camera_from_lidar, points)
    order = np.argsort(-ranges)
    colours = colormaps["turbo"](np.clip(ranges[order] / MAX_DEPTH_M, 0, 1))[:, [2, 1, 0]] * 255
    dots = image.copy()
    for (u, v), colour in zip(np.rint(pixels[order]).astype(int), colours.astype(int)):
        cv2.circle(dots, (int(u), int(v)), radius, tuple(int(c) for c in colour), -1, lineType=cv2.LINE_AA)
    return np.concatenate([cv2.addWeighted(dots, opacity, image, 1.0 - opacity, 0.0), range_colour_bar(image.shape[0])],
                          axis=1)


def range_colour_bar(height: int, width: int = 64, step_m: float = 10.0) -> np.ndarray:
    """A ``(height, width, 3)`` BGR legend of the overlay colours: range 0 m at the bottom to ``MAX_DEPTH_M`` at the
    top, labelled every ``step_m`` metres."""
    bar = np.full((height, width, 3), 255, np.uint8)
    top, bottom = 28, height - 10
    rows = np.arange(top, bottom)
    colours = colormaps["turbo"](1.0 - (rows - top) / max(1, bottom - top - 1))[:, [2, 1, 0]] * 255
    bar[top:bottom, 4:16] = colours[:, None, :].astype(np.uint8)
    scale = max(0.3, min(0.5, height / 1000))
    for metres in np.arange(0.0, MAX_DEPTH_M + 1e-9, step_m):
        row = int(round(bottom - 1 - metres / MAX_DEPTH_M * (bottom - top - 1)))
        cv2.line(bar, (16, row), (20, row), (0, 0, 0), 1)
        cv2.putText(bar, f"{metres:g}", (22, row + 4), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(bar, "range m", (2, 12), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return bar
