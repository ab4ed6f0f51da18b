"""Rigid transforms: 4x4 matrices, rotation vectors and the quaternion form written to files."""
from __future__ import annotations

import numpy as np
from pyquaternion import Quaternion
from scipy.spatial.transform import Rotation


def matrix(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 ``[R | t]`` from (3, 3) and (3,)."""
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation, translation
    return out


def from_vector(vector: np.ndarray) -> np.ndarray:
    """4x4 from ``(rx, ry, rz, tx, ty, tz)`` (rotation vector in radians, metres)."""
    return matrix(Rotation.from_rotvec(vector[:3]).as_matrix(), vector[3:])


def to_vector(transform: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(transform[:3, :3]).as_rotvec(), transform[:3, 3]])


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation taking ``b``'s rotation to ``a``'s, degrees."""
    return float(np.degrees(Rotation.from_matrix(a[:3, :3] @ b[:3, :3].T).magnitude()))


def to_record(transform: np.ndarray) -> dict:
    """JSON form: the 4x4 matrix and translation + unit quaternion (w, x, y, z)."""
    quaternion = Quaternion(matrix=transform[:3, :3], atol=1e-6)
    return {"matrix": transform.tolist(), "translation": transform[:3, 3].tolist(),
            "rotation_wxyz": [quaternion.w, quaternion.x, quaternion.y, quaternion.z]}
