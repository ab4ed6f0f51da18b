"""``calibkit.boxes``: corners in nuScenes' order (closed form) and box edges drawn through a fisheye exactly where
OpenCV's omnidir model projects the edge points, split where the edge leaves the lens's field of view."""
import math

import cv2
import numpy as np

import calibkit
from calibkit.boxes import EDGE_SAMPLES, EDGES, box_corners, edge_points, edge_polylines
from calib_cameras import KITTI360_YAMLS


def omnidir(camera, points):
    K = np.array([[camera.gamma1, 0.0, camera.u0], [0.0, camera.gamma2, camera.v0], [0.0, 0.0, 1.0]])
    D = np.array([[camera.k1, camera.k2, camera.p1, camera.p2]])
    uv, _ = cv2.omnidir.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, camera.xi, D)
    return uv.reshape(-1, 2)


def test_corners_and_edge_points_of_a_turned_box():
    box = np.array([1.0, 2.0, 3.0, 4.0, 2.0, 1.0, math.pi / 2])
    corners = box_corners(box)
    np.testing.assert_allclose(corners[0], [0.0, 4.0, 3.5], atol=1e-12)  # front-left-top: length along +y
    points = edge_points(corners)
    assert points.shape == (12, EDGE_SAMPLES, 3)
    for (a, b), edge in zip(EDGES, points):
        np.testing.assert_allclose(edge[[0, -1]], corners[[a, b]], atol=1e-12)
        assert np.isclose(np.abs(np.diff(corners[[a, b]], axis=0)).sum(), np.abs(edge[-1] - edge[0]).sum())


def test_edges_follow_the_fisheye_as_opencv_projects_them():
    camera = calibkit.load_camera(KITTI360_YAMLS[0])
    ahead = np.array([0.5, 0.2, 6.0, 4.0, 1.8, 1.5, 0.3])  # camera frame: z forward; the "z" of the box is camera z
    lines = edge_polylines(camera, np.eye(4), ahead, offset=(10.0, 20.0))
    assert len(lines) == 12 and all(len(line) == EDGE_SAMPLES for line in lines)
    expected = omnidir(camera, edge_points(box_corners(ahead)).reshape(-1, 3)) - [10.0, 20.0]
    np.testing.assert_allclose(np.concatenate(lines), expected, atol=1e-6)
    bend = max(np.abs(line - np.linspace(line[0], line[-1], EDGE_SAMPLES)).max() for line in lines)
    assert bend > 1.0  # a fisheye bends the edges: straight lines between the corners would miss them


def test_an_edge_leaving_the_field_of_view_splits_into_runs():
    camera = calibkit.Pinhole(300.0, 300.0, 320.0, 240.0, 640, 480)
    across = np.array([0.0, 0.0, 0.0, 6.0, 1.0, 1.0, 0.0])  # centred on the camera: half its points behind it
    camera_from_box = np.eye(4)
    camera_from_box[:3, :3] = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]  # box x (length) -> camera z
    lines = edge_polylines(camera, camera_from_box, across)
    # the front face (camera z = 3) is whole, the four length edges keep their 8 of 16 samples in front (z > 0),
    # and the rear face (z = -3) is not drawn
    assert sorted(len(line) for line in lines) == [8] * 4 + [EDGE_SAMPLES] * 4
