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
                 radius: int = 1) -> np.ndarray:
    """A copy of ``image`` ``(h, w, 3)`` BGR with the points drawn, near ones first under far ones (turbo map)."""
    pixels, ranges = project_points(camera, camera_from_lidar, points)
    order = np.argsort(-ranges)
    colours = colormaps["turbo"](np.clip(ranges[order] / MAX_DEPTH_M, 0, 1))[:, [2, 1, 0]] * 255
    canvas = image.copy()
    for (u, v), colour in zip(np.rint(pixels[order]).astype(int), colours.astype(int)):
        cv2.circle(canvas, (int(u), int(v)), radius, tuple(int(c) for c in colour), -1, lineType=cv2.LINE_AA)
    return canvas
