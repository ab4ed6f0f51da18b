"""Boxes as a camera sees them, in MMDetection3D's ``cam_instances`` form, through the camera's true model.

Its 2-D ``bbox`` ``[x1, y1, x2, y2]`` bounds the projections of points sampled along its twelve edges that fall
inside ``[0, W] x [0, H]`` of the stored image (a fisheye bends the edges, so the corners alone do not bound them).
The camera sees the box when that 2-D box is at least ``MIN_PIXELS`` wide and high and its centre projects;
``center_2d`` is the projected box centre and ``depth`` its camera z. ``bbox_3d`` is the box in the camera frame (x right, y down, z forward) in the layout of MMDetection3D's
``CameraInstance3DBoxes``: ``[x, y, z, l, h, w, yaw]`` with the gravity centre, and the yaw about the camera's y axis
that turns the camera x axis onto the box's length direction (heading ``(cos yaw, 0, -sin yaw)``).
"""
from __future__ import annotations

import numpy as np

from calibkit.boxes import box_corners, edge_points
from calibkit.models import CameraModel

MIN_PIXELS = 1.0


def camera_yaw(heading: np.ndarray) -> float:
    """Yaw about the camera y axis of a camera-frame heading vector ``(3,)`` (see the module docstring)."""
    return float(np.arctan2(-heading[2], heading[0]))


def camera_instance(camera: CameraModel, offset: tuple[int, int], image_size: tuple[int, int],
                    cam_from_lidar: np.ndarray, box: np.ndarray, velocity: np.ndarray, label: int) -> dict | None:
    """The ``cam_instances`` entry of a LiDAR-frame box ``[x, y, z, l, w, h, yaw]`` with LiDAR-frame ``velocity``
    ``(2,)`` for one camera (``offset``: the stored image's window in the calibrated one; ``image_size``: ``(W, H)``
    of the stored image), or None when the camera does not see it."""
    rotation, translation = cam_from_lidar[:3, :3], cam_from_lidar[:3, 3]
    points = edge_points(box_corners(box)).reshape(-1, 3) @ rotation.T + translation
    uv, valid = camera.project(points)
    width, height = image_size
    uv = uv - np.asarray(offset, dtype=np.float64)
    inside = valid & (uv[:, 0] >= 0) & (uv[:, 0] <= width) & (uv[:, 1] >= 0) & (uv[:, 1] <= height)
    centre = rotation @ box[:3] + translation
    centre_uv, centre_valid = camera.project(centre[None])
    if not inside.any() or not centre_valid[0]:
        return None
    seen = uv[inside]
    x1, y1 = seen.min(axis=0)
    x2, y2 = seen.max(axis=0)
    if x2 - x1 < MIN_PIXELS or y2 - y1 < MIN_PIXELS:
        return None
    heading = rotation @ np.array([np.cos(box[6]), np.sin(box[6]), 0.0])
    length, width_3d, height_3d = box[3:6]
    speed = rotation @ np.array([velocity[0], velocity[1], 0.0])
    return {"bbox": [float(x1), float(y1), float(x2), float(y2)], "bbox_label": label, "bbox_label_3d": label,
            "bbox_3d": [*map(float, centre), float(length), float(height_3d), float(width_3d), camera_yaw(heading)],
            "bbox_3d_isvalid": True, "center_2d": (centre_uv[0] - np.asarray(offset)).tolist(),
            "depth": float(centre[2]), "velocity": [float(speed[0]), float(speed[2])]}
