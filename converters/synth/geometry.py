"""Rigid-transform helpers over shaped arrays.

Every pose is a 4x4 homogeneous matrix ``T_a_b`` (shape ``(..., 4, 4)``) mapping b-coordinates to a-coordinates.
Frames are right-handed; yaw is the rotation about +z from +x (counter-clockwise seen from above).
"""
from __future__ import annotations

import numpy as np


def rotation_z(yaw):
    """Yaw angles ``(...)`` -> rotation matrices ``(..., 3, 3)`` about +z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)], -2)


def pose_matrix(rotation, translation):
    """Rotation ``(..., 3, 3)`` and translation ``(..., 3)`` -> homogeneous ``(..., 4, 4)``."""
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    shape = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def pose_from_xyz_yaw(xyz, yaw):
    """Positions ``(..., 3)`` and yaw ``(...)`` -> z-up poses ``(..., 4, 4)``."""
    return pose_matrix(rotation_z(yaw), xyz)


def invert_pose(pose):
    """Inverse of rigid poses ``(..., 4, 4)``."""
    pose = np.asarray(pose, dtype=np.float64)
    rotation_t = np.swapaxes(pose[..., :3, :3], -1, -2)
    return pose_matrix(rotation_t, -np.einsum("...ij,...j->...i", rotation_t, pose[..., :3, 3]))


def transform_points(pose, points):
    """Apply poses ``(..., 4, 4)`` to points ``(..., 3)`` (broadcasting over the leading axes)."""
    pose = np.asarray(pose, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...j->...i", pose[..., :3, :3], points) + pose[..., :3, 3]


def rotate_vectors(pose, vectors):
    """Apply only the rotation of poses ``(..., 4, 4)`` to vectors ``(..., 3)``."""
    return np.einsum("...ij,...j->...i", np.asarray(pose, dtype=np.float64)[..., :3, :3], vectors)


def yaw_of(rotation):
    """Heading ``(...)`` of the x axis of rotations ``(..., 3, 3)`` projected on the xy plane."""
    rotation = np.asarray(rotation)
    return np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def box_corners(center, size, yaw):
    """Corners ``(..., 8, 3)`` of z-up boxes: centre ``(..., 3)``, size ``(..., 3)`` = (l, w, h), yaw ``(...)``.

    Corner order follows the KITTI-360 unit-cube vertices (x = length, y = width, z = height)."""
    unit = KITTI360_UNIT_CUBE
    local = unit * np.asarray(size, dtype=np.float64)[..., None, :]
    rotation = rotation_z(yaw)
    return np.einsum("...ij,...kj->...ki", rotation, local) + np.asarray(center, dtype=np.float64)[..., None, :]


# KITTI-360 released-file vertex order (kitti360Scripts issue #6): v0 (+,+,+), v1 (+,+,-), v2 (+,-,+), v3 (+,-,-),
# v4 (-,+,-), v5 (-,+,+), v6 (-,-,-), v7 (-,-,+).
KITTI360_UNIT_CUBE = 0.5 * np.array(
    [[1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1], [-1, 1, -1], [-1, 1, 1], [-1, -1, -1], [-1, -1, 1]], dtype=np.float64)
