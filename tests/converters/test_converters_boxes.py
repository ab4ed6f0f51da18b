"""The fast point-in-box count equals a brute-force count of every point against every box; box transforms map the
unit cube onto the box; tokens equal uuid5."""
from __future__ import annotations

import uuid

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from converters.boxes import box_parameters, box_transforms, count_points_in_boxes
from converters.nuscenes_store import TOKEN_NAMESPACE, token


def brute_force(points: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Unit-cube coordinates of every point in every box by a linear solve, boundary included."""
    return np.array([int(np.all(np.abs(np.linalg.solve(t[:3, :3], (points - t[:3, 3]).T)) <= 0.5, axis=0).sum())
                     for t in transforms], dtype=np.int64)


def random_boxes(rng: np.random.Generator, count: int, spread: float, tilt: float) -> np.ndarray:
    """Boxes of 0.1-12 m with any yaw and roll/pitch up to ``tilt`` radians, centres within ``spread`` m."""
    angles = np.column_stack([rng.uniform(-tilt, tilt, count), rng.uniform(-tilt, tilt, count),
                              rng.uniform(-np.pi, np.pi, count)])
    transforms = np.tile(np.eye(4), (count, 1, 1))
    transforms[:, :3, :3] = Rotation.from_euler("xyz", angles).as_matrix() * rng.uniform(0.1, 12.0, (count, 1, 3))
    transforms[:, :3, 3] = rng.uniform(-spread, spread, (count, 3)) * [1, 1, 0.05]
    return transforms


@pytest.mark.parametrize("seed", range(4))
def test_counts_equal_brute_force(seed):
    rng = np.random.default_rng(seed)
    transforms = random_boxes(rng, 80, 60.0, 0.3 if seed % 2 else 0.0)
    transforms[:3, :3, 3] = [[150.0, 150.0, 0.0], [-150.0, 120.0, 0.0], [0.0, -180.0, 0.0]]   # beyond the scan
    around = transforms[rng.integers(3, 80, 40000), :3, 3] + rng.normal(0, 3, (40000, 3))   # dense near boxes
    points = np.vstack([around, rng.uniform(-100, 100, (20000, 3)), [[5e4, -3e4, 10.0]]])   # plus a far outlier
    expected = brute_force(points, transforms)
    assert expected.sum() > 5000 and (expected == 0).any()
    for cell in (0.25, 2.0, 50.0):
        np.testing.assert_array_equal(count_points_in_boxes(points, transforms, cell), expected)


def test_boxes_outside_the_scan_and_empty_inputs():
    rng = np.random.default_rng(9)
    points = rng.uniform(-10, 10, (500, 3))
    transforms = random_boxes(rng, 5, 10.0, 0.0)
    transforms[0, :3, 3] = [500.0, 0.0, 0.0]           # beyond every point
    transforms[1, :3, :3] = np.diag([100.0, 100.0, 100.0])   # holds the whole scan
    transforms[1, :3, 3] = 0.0
    counts = count_points_in_boxes(points, transforms)
    np.testing.assert_array_equal(counts, brute_force(points, transforms))
    assert counts[0] == 0 and counts[1] == 500
    assert count_points_in_boxes(np.zeros((0, 3)), transforms).tolist() == [0] * 5
    assert count_points_in_boxes(points, np.zeros((0, 4, 4))).shape == (0,)


def test_points_on_cell_edges_and_box_faces():
    """Points exactly on grid-cell edges and on box faces (boundary included) of axis-aligned boxes."""
    grid = np.stack(np.meshgrid(np.arange(-4.0, 4.01, 0.5), np.arange(-4.0, 4.01, 0.5), [0.0, 1.0]), -1)
    points = grid.reshape(-1, 3)
    transforms = box_transforms([[0.0, 0.0, 0.5, 2.0, 3.0, 1.0, 0.0], [1.5, -1.0, 0.0, 1.0, 1.0, 2.0, 0.0]])
    for cell in (0.5, 1.0, 2.0):
        np.testing.assert_array_equal(count_points_in_boxes(points, transforms, cell), brute_force(points, transforms))
    assert count_points_in_boxes(points, transforms, 1.0).tolist() == [5 * 7 * 2, 3 * 3 * 2]


def test_box_transforms_map_the_unit_cube_onto_the_box():
    rng = np.random.default_rng(8)
    boxes = np.column_stack([rng.uniform(-50, 50, (20, 3)), rng.uniform(0.2, 10, (20, 3)),
                             rng.uniform(-np.pi, np.pi, 20)])
    for box, transform in zip(boxes, box_transforms(boxes)):
        corner = transform @ [0.5, 0.5, 0.5, 1.0]
        c, s = np.cos(box[6]), np.sin(box[6])
        expected = box[:3] + np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ (box[3:6] / 2)
        np.testing.assert_allclose(corner[:3], expected, atol=1e-12)
        centre, size, yaw = box_parameters(transform)
        np.testing.assert_allclose([*centre, *size, yaw], box, atol=1e-12)
    assert box_transforms(np.zeros((0, 7))).shape == (0, 4, 4)


def test_tokens_are_uuid5_of_the_keys():
    for keys in [("sample", "kitti360", "2013_05_28_drive_0000_sync", 7), ("attribute", "dynamic.static"), ("é",)]:
        assert token(*keys) == uuid.uuid5(TOKEN_NAMESPACE, "/".join(map(str, keys))).hex
