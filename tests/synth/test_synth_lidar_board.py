"""``calibkit synth-lidar-board``: the LiDAR board returns lie on the true board plane within the range noise,
inside the board, and the rendered corners are where the true pose projects them."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import calibkit
from calibkit.cli import main
from calibkit.fit.corners import board_points, detect_corners
from converters.synth.lidar_board import RANGE_NOISE_M, board_outline

PATTERN, SQUARE = (7, 5), 0.1


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lidar-board")
    calibkit.save_camera(calibkit.OCam.equidistant(640, 640, 185.0, order=6), folder / "lens.json")
    assert main(["synth-lidar-board", str(folder / "set"), "--camera", str(folder / "lens.json"), "--poses", "3",
                 "--seed", "4"]) == 0
    return folder / "set"


def test_board_returns_lie_on_the_true_plane(scene):
    truth = json.loads((scene / "synthetic_ground_truth.json").read_text())
    assert truth["pattern"] == list(PATTERN) and truth["square"] == SQUARE
    for frame in truth["frames"]:
        records = np.fromfile(scene / "lidar" / f"{frame['frame']}.bin", "<f4").reshape(-1, 4)
        points = records[:, :3].astype(float)
        lidar_from_board = np.array(frame["lidar_from_board"])
        in_board = (points - lidar_from_board[:3, 3]) @ lidar_from_board[:3, :3]   # board frame
        outline = board_outline(PATTERN, SQUARE)
        inside = np.all((in_board[:, :2] > outline[0, :2] - 0.02) & (in_board[:, :2] < outline[2, :2] + 0.02), 1)
        near = inside & (np.abs(in_board[:, 2]) < 6 * RANGE_NOISE_M)
        distance = in_board[near, 2]
        assert abs(near.sum() - frame["board_returns"]) <= 0.01 * frame["board_returns"] + 3
        # range noise along the beam, seen along the normal: RMS at most the range sigma, zero mean
        assert 0.4 * RANGE_NOISE_M < np.sqrt(np.mean(distance ** 2)) < 1.1 * RANGE_NOISE_M
        assert abs(distance.mean()) < 3 * RANGE_NOISE_M / np.sqrt(near.sum())
        # the ground and the wall are in the scan too
        assert np.sum(np.abs(points[:, 2] - truth["ground_z"]) < 0.06) > 10 * near.sum()
        assert np.sum(np.abs(points[:, 0] - truth["wall_x"]) < 0.06) > near.sum()
        reflectance = records[near, 3]
        assert reflectance.min() < 0.2 < 0.6 < reflectance.max()   # black squares and the white border


def test_images_show_the_board_at_the_true_pose(scene):
    truth = json.loads((scene / "synthetic_ground_truth.json").read_text())
    camera = calibkit.load_camera(scene / "camera.json")
    camera_from_lidar = np.array(truth["camera_from_lidar"])
    corners = board_points(PATTERN, SQUARE)
    for frame in truth["frames"]:
        pose = camera_from_lidar @ np.array(frame["lidar_from_board"])
        expected, valid = camera.project(corners @ pose[:3, :3].T + pose[:3, 3])
        assert valid.all()
        gray = cv2.imread(str(scene / "image" / f"{frame['frame']}.png"), cv2.IMREAD_GRAYSCALE)
        found = detect_corners(gray, PATTERN, camera).corners
        assert found is not None
        error = np.minimum(np.linalg.norm(found - expected, axis=1).max(),      # 180-deg symmetric board
                           np.linalg.norm(found[::-1] - expected, axis=1).max())
        assert error < 0.5


def test_same_seed_same_bytes_and_bad_arguments(scene, tmp_path, capsys):
    assert main(["synth-lidar-board", str(tmp_path / "again"), "--camera", str(scene / "camera.json"),
                 "--poses", "3", "--seed", "4"]) == 0
    for name in ("lidar/000002.bin", "image/000002.png", "synthetic_ground_truth.json"):
        assert (tmp_path / "again" / name).read_bytes() == (scene / name).read_bytes()
    assert main(["synth-lidar-board", str(tmp_path / "rig"), "--camera", str(scene / "camera.json"),
                 str(scene / "camera.json"), "--poses", "2"]) == 2
    assert "--camera-pose: give one per camera" in capsys.readouterr().err
    assert not (tmp_path / "rig").exists()
