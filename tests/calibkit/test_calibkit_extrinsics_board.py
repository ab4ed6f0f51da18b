"""``fit-extrinsics --method board`` on simulated board scenes (converters.synth.lidar_board): accuracy against the
simulator's ground truth for one camera and a two-camera rig, and the bad-input cases (exit 2, no output)."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.cli import main
from calibkit.extrinsics.board_fit import plane_start
from calibkit.extrinsics.commands import parse_init
from calibkit.extrinsics.rigid import from_vector, rotation_angle_deg
from converters.synth.lidar_board import RANGE_NOISE_M, random_lidar_board_pose, render_view, scan_board

PATTERN, SQUARE = (7, 5), 0.1
RIG_POSES = ("0.25,0.25,-0.3,-93,2,-55", "0.2,-0.25,-0.35,-91,-1,-125")


def _fit(tmp_path, cameras, lidar, images, out="out", extra=()):
    out = tmp_path / out
    code = main(["fit-extrinsics", "--method", "board", "--camera", *map(str, cameras), "--lidar", *map(str, lidar),
                 "--images", *map(str, images), "--pattern", "7x5", "--square", "0.1", "--out", str(out), *extra])
    return code, out


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    folder = tmp_path_factory.mktemp("board-single")
    calibkit.save_camera(calibkit.OCam.equidistant(640, 640, 185.0, order=6), folder / "lens.json")
    assert main(["synth-lidar-board", str(folder / "set"), "--camera", str(folder / "lens.json"), "--poses", "20",
                 "--seed", "7"]) == 0
    return folder / "set"


def _errors(fitted, truth):
    return rotation_angle_deg(fitted, truth), float(np.linalg.norm(fitted[:3, 3] - truth[:3, 3]))


def test_plane_start_is_exact_on_exact_planes():
    rng = np.random.default_rng(5)
    truth = from_vector(np.array([0.3, -1.2, 0.4, 0.2, -0.1, 0.5]))
    lidar_normals = rng.normal(size=(4, 3))
    lidar_normals /= np.linalg.norm(lidar_normals, axis=1, keepdims=True)
    lidar_offsets = rng.uniform(1, 4, 4)
    camera_normals = lidar_normals @ truth[:3, :3].T
    camera_offsets = lidar_offsets + camera_normals @ truth[:3, 3]
    np.testing.assert_allclose(plane_start(camera_normals, camera_offsets, lidar_normals, lidar_offsets), truth,
                               atol=1e-12)


def test_single_camera_through_the_cli(single, tmp_path, capsys):
    code, out = _fit(tmp_path, [single / "camera.json"], [single / "lidar"], [single / "image"])
    assert code == 0, capsys.readouterr().err
    truth = np.array(json.loads((single / "synthetic_ground_truth.json").read_text())["camera_from_lidar"])
    document = json.loads((out / "extrinsics.json").read_text())
    fitted = np.array(document["camera_from_lidar"]["matrix"])
    rotation_error, translation_error = _errors(fitted, truth)
    assert rotation_error <= 0.1 and translation_error <= 0.01
    camera = document["cameras"][0]
    std = np.array(camera["translation_std_m"])
    assert np.all(std > 0) and translation_error < 5 * np.linalg.norm(std) + 1e-3
    assert np.all(np.array(camera["rotation_std_deg"]) > 0)
    assert len(camera["per_frame"]) == 20 and camera["residual_unit"] == "mm"
    for frame in camera["per_frame"]:  # LiDAR returns against the plane the camera alone saw: noise, no offset
        assert frame["plane_rms_mm"] < 1.2e3 * RANGE_NOISE_M and abs(frame["plane_mean_mm"]) < 4.0
    assert (out / "report.html").is_file() and list(out.glob("overlay_*.png"))


def test_rig_of_two_cameras_in_one_fit(tmp_path, capsys):
    lenses = [calibkit.OCam.equidistant(640, 640, 185.0, order=6),
              calibkit.DoubleSphere(fx=230.0, fy=230.0, cx=319.5, cy=319.5, xi=-0.2, alpha=0.6, width=640,
                                    height=640)]
    files = []
    for number, lens in enumerate(lenses, 1):
        files.append(tmp_path / f"lens_{number}.json")
        calibkit.save_camera(lens, files[-1])
    rig = tmp_path / "rig"
    assert main(["synth-lidar-board", str(rig), "--camera", *map(str, files), "--poses", "16", "--seed", "3",
                 *[f"--camera-pose={pose}" for pose in RIG_POSES]]) == 0
    code, out = _fit(tmp_path, [rig / "camera_1.json", rig / "camera_2.json"], [rig / "lidar"],
                     [rig / "image_1", rig / "image_2"])
    assert code == 0, capsys.readouterr().err
    truth = json.loads((rig / "synthetic_ground_truth.json").read_text())
    document = json.loads((out / "extrinsics.json").read_text())
    assert len(document["cameras"]) == 2
    for fitted, expected, pose in zip(document["cameras"], truth["cameras"], RIG_POSES):
        np.testing.assert_allclose(expected["camera_from_lidar"], parse_init(pose), atol=1e-9)
        fitted_matrix, expected_matrix = (np.array(fitted["camera_from_lidar"]["matrix"]),
                                          np.array(expected["camera_from_lidar"]))
        rotation_error, translation_error = _errors(fitted_matrix, expected_matrix)
        # each camera sees ~11 of the 16 boards whole; with this seed's draw the error is ~0.1 deg in both (seeds 4
        # and 5 give 0.02-0.05 deg, 48 poses 0.03 deg: noise of the few boards, not a bias), within 3 reported std
        # in every axis
        assert rotation_error <= 0.15 and translation_error <= 0.01
        error = np.r_[Rotation.from_matrix(fitted_matrix[:3, :3] @ expected_matrix[:3, :3].T).as_rotvec(degrees=True),
                      fitted_matrix[:3, 3] - expected_matrix[:3, 3]]
        assert np.all(np.abs(error) <= 3 * np.r_[fitted["rotation_std_deg"], fitted["translation_std_m"]]), error


def _subset(single, folder, frames):
    for sub in ("lidar", "image"):
        (folder / sub).mkdir(parents=True)
        for frame in frames:
            suffix = ".bin" if sub == "lidar" else ".png"
            shutil.copy(single / sub / f"{frame}{suffix}", folder / sub / f"{frame}{suffix}")
    return folder


def test_too_few_boards_names_the_skipped_frames(single, tmp_path, capsys):
    data = _subset(single, tmp_path / "few", ["000000", "000001", "000002"])
    cv2.imwrite(str(data / "image" / "000002.png"), np.full((640, 640, 3), 120, np.uint8))   # no board in view
    code, out = _fit(tmp_path, [single / "camera.json"], [data / "lidar"], [data / "image"])
    message = capsys.readouterr().err
    assert code == 2 and "camera.json: 2 usable board(s) found in 3 frames, at least 3 needed" in message
    assert "000002 (image: no complete 7x5 board found)" in message and message.count("\n") == 1
    assert not (out / "extrinsics.json").exists()


def test_nan_scan_and_missing_pattern(single, tmp_path, capsys):
    data = _subset(single, tmp_path / "nan", ["000000", "000001", "000002", "000003"])
    records = np.fromfile(data / "lidar" / "000001.bin", "<f4").reshape(-1, 4)
    records[10, 1] = np.nan
    records.tofile(data / "lidar" / "000001.bin")
    code, out = _fit(tmp_path, [single / "camera.json"], [data / "lidar"], [data / "image"])
    message = capsys.readouterr().err
    assert code == 2 and "000001.bin: points: 1 of" in message and "NaN" in message
    assert not (out / "extrinsics.json").exists()
    code = main(["fit-extrinsics", "--method", "board", "--camera", str(single / "camera.json"), "--lidar",
                 str(single / "lidar"), "--images", str(single / "image"), "--out", str(tmp_path / "o2")])
    assert code == 2 and "--pattern and --square" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()


def test_parallel_boards_are_degenerate(single, tmp_path, capsys):
    camera = calibkit.load_camera(single / "camera.json")
    table = calibkit.ray_table(camera)
    camera_from_lidar = np.array(json.loads((single / "synthetic_ground_truth.json").read_text())["camera_from_lidar"])
    rng = np.random.default_rng(2)
    base = random_lidar_board_pose(camera_from_lidar, PATTERN, SQUARE, rng)
    for sub in ("lidar", "image"):
        (tmp_path / "flat" / sub).mkdir(parents=True)
    for index, shift in enumerate(([0, 0, 0], [0, 0.15, 0.05], [0.3, -0.1, 0.0], [0.2, 0.1, -0.05])):
        pose = base.copy()
        pose[:3, 3] += shift   # translated, never turned: every board normal is the same
        points, reflectance, _ = scan_board(pose, PATTERN, SQUARE, rng)
        np.concatenate([points, reflectance[:, None]], 1).astype("<f4").tofile(tmp_path / "flat" / "lidar" /
                                                                              f"{index:06d}.bin")
        view = render_view(camera, camera_from_lidar @ pose, PATTERN, SQUARE, rng, table)
        cv2.imwrite(str(tmp_path / "flat" / "image" / f"{index:06d}.png"), np.repeat(view.image[..., None], 3, -1))
    code, out = _fit(tmp_path, [single / "camera.json"], [tmp_path / "flat" / "lidar"], [tmp_path / "flat" / "image"])
    message = capsys.readouterr().err
    assert code == 2 and "camera.json: degenerate board poses: the 4 usable board normals spread only 0.0 deg" \
        in message
    assert not (out / "extrinsics.json").exists()
