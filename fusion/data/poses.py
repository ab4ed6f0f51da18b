"""Rigid transforms of nuScenes records and boxes (translation + quaternion [w, x, y, z], pyquaternion).

nuScenes boxes are ``(translation, size = (w, l, h), rotation)``; the detector's boxes are
``(x, y, z, l, w, h, yaw, vx, vy)`` (:mod:`fusion.models.heads.box_coding`).
"""
from __future__ import annotations

import math

import numpy as np
from pyquaternion import Quaternion


def transform_matrix(translation, rotation) -> np.ndarray:
    """4x4 matrix of a record's ``translation`` [3] and ``rotation`` [w, x, y, z] (source -> target frame)."""
    matrix = np.eye(4)
    matrix[:3, :3] = Quaternion(rotation).rotation_matrix
    matrix[:3, 3] = translation
    return matrix


def yaw_of(rotation_matrix: np.ndarray) -> float:
    """Heading about +z of a 3x3 rotation (x axis projected on the ground)."""
    return math.atan2(rotation_matrix[1, 0], rotation_matrix[0, 0])


def boxes_to_ego(annotations: list[dict], velocities: np.ndarray, ego_to_global: np.ndarray) -> np.ndarray:
    """Global nuScenes annotations -> ``[M, 9]`` ego boxes ``(x, y, z, l, w, h, yaw, vx, vy)``.

    ``velocities`` ``[M, 2]`` are global xy velocities (NaN where unknown), rotated into the ego frame.
    """
    global_to_ego = np.linalg.inv(ego_to_global)
    boxes = np.zeros((len(annotations), 9))
    for row, (annotation, velocity) in enumerate(zip(annotations, velocities)):
        box_to_global = transform_matrix(annotation["translation"], annotation["rotation"])
        box_to_ego = global_to_ego @ box_to_global
        width, length, height = annotation["size"]
        planar = global_to_ego[:2, :2] @ np.asarray(velocity, dtype=float)
        boxes[row] = [*box_to_ego[:3, 3], length, width, height, yaw_of(box_to_ego[:3, :3]), *planar]
    return boxes


def boxes_to_global(boxes: np.ndarray, ego_to_global: np.ndarray) -> list[dict]:
    """``[K, 9]`` ego boxes -> nuScenes ``translation``, ``size`` (w, l, h), ``rotation``, ``velocity`` (global)."""
    u, _, vt = np.linalg.svd(ego_to_global[:3, :3])  # re-orthonormalise before the quaternion conversion
    rotation = Quaternion(matrix=u @ vt)
    out = []
    for x, y, z, length, width, height, yaw, vx, vy in np.asarray(boxes, dtype=float):
        centre = ego_to_global[:3, :3] @ [x, y, z] + ego_to_global[:3, 3]
        orientation = rotation * Quaternion(axis=[0.0, 0.0, 1.0], angle=yaw)
        velocity = ego_to_global[:2, :2] @ [vx, vy]
        out.append({"translation": centre.tolist(), "size": [float(width), float(length), float(height)],
                    "rotation": [float(e) for e in orientation.elements], "velocity": velocity.tolist()})
    return out
