"""Vectorised rotations and sensor records against independent references: pyquaternion (the nuScenes devkit's
quaternion library) for quaternions, the straightforward numpy selection for LiDAR records."""
from __future__ import annotations

import numpy as np
import pytest
from pyquaternion import Quaternion
from scipy.spatial.transform import Rotation

from converters.dur360bev import read_points
from converters.nuscenes_store import pose_records
from converters.rotations import matrix_quaternions, orthonormal, yawed_quaternions
from converters.sensor_files import lidar_buffer


def same_rotation(q: np.ndarray, reference: Quaternion) -> bool:
    """Equal to 1e-9 as rotations (q and -q are one rotation) and canonical (w >= 0)."""
    expected = np.array(reference.elements)
    return q[0] >= 0 and min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-9


@pytest.fixture
def rotations() -> np.ndarray:
    """Random rotations, including near half-turns, perturbed by 1e-6 as products with 6-decimal calibrations."""
    rng = np.random.default_rng(3)
    matrices = Rotation.random(200, random_state=4).as_matrix()
    matrices[:20] = Rotation.from_rotvec(rng.normal(size=(20, 3)) * 1e-3 + [np.pi, 0, 0]).as_matrix()
    return matrices + rng.normal(0, 1e-6, matrices.shape)


def test_matrix_quaternions_equal_pyquaternion(rotations):
    quaternions = matrix_quaternions(rotations)
    for matrix, q in zip(rotations, quaternions):
        u, _, vt = np.linalg.svd(matrix)
        nearest = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
        assert same_rotation(q, Quaternion(matrix=nearest))
    np.testing.assert_allclose(np.linalg.det(orthonormal(rotations)), 1.0, atol=1e-12)


def test_pose_records_keep_translation_and_rotation(rotations):
    matrices = np.tile(np.eye(4), (len(rotations), 1, 1))
    matrices[:, :3, :3] = orthonormal(rotations)
    matrices[:, :3, 3] = np.random.default_rng(5).normal(0, 1e3, (len(rotations), 3))
    for record, matrix in zip(pose_records(matrices), matrices):
        assert record["translation"] == matrix[:3, 3].tolist()
        np.testing.assert_allclose(Quaternion(record["rotation"]).rotation_matrix, matrix[:3, :3], atol=1e-12)


def test_yawed_quaternions_equal_the_pyquaternion_product(rotations):
    yaws = np.random.default_rng(6).uniform(-np.pi, np.pi, len(rotations))
    frames = matrix_quaternions(rotations)
    for frame, yaw in zip(frames, yaws):
        q = yawed_quaternions(frame, [yaw])[0]
        assert same_rotation(q, Quaternion(frame) * Quaternion(axis=[0.0, 0.0, 1.0], angle=yaw))
    level = yawed_quaternions([1.0, 0.0, 0.0, 0.0], yaws)
    np.testing.assert_allclose(level, np.column_stack([np.cos(yaws / 2), 0 * yaws, 0 * yaws, np.sin(yaws / 2)]),
                               atol=1e-15)


def test_lidar_records_and_ouster_points(tmp_path):
    rng = np.random.default_rng(7)
    four = rng.normal(size=(300, 4)).astype("<f4")
    stored = np.frombuffer(lidar_buffer(four).tobytes(), "<f4").reshape(-1, 5)
    assert np.array_equal(stored[:, :4], four) and not stored[:, 4].any()
    five = rng.normal(size=(300, 5)).astype("<f4")
    assert lidar_buffer(five).tobytes() == five.tobytes()
    ouster = rng.normal(size=(300, 9)).astype("<f4")
    ouster[::3, 8] = 0.0                               # no return
    (tmp_path / "scan.bin").write_bytes(ouster.tobytes())
    np.testing.assert_array_equal(read_points(tmp_path / "scan.bin"), ouster[ouster[:, 8] > 0][:, [0, 1, 2, 3, 6]])
