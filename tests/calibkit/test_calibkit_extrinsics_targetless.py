"""Targetless LiDAR–camera refinement on a simulated KITTI-360 drive, checked against the simulator's calibration.

The replica has 8 frames at half scale (700x700 fisheyes) to keep the test near a minute; with 8 instead of the
20 frames of the issue's target the translation bound is 4 cm (bench/extrinsics_targetless.py measures 20 frames
against the 0.3 deg / 3 cm target).
"""
from __future__ import annotations

import dataclasses
import json
import shutil

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibkit import Pinhole
from calibkit.cli import main
from calibkit.cli_support import UserError
from calibkit.extrinsics import targetless
from calibkit.extrinsics.edges import distance_map, lidar_edges, sample
from calibkit.extrinsics.frames import pair_frames
from calibkit.extrinsics.mutual_information import mutual_information
from calibkit.extrinsics.problem import CameraInput, ExtrinsicRequest
from calibkit.extrinsics.rigid import rotation_angle_deg
from calibkit.extrinsics.targetless import project
from calibkit.extrinsics.time_pairing import pair_by_time
from calibkit.io import load_camera
from calibkit.io.kitti360_calib import read_transforms
from converters.cli import main as convertkit

SEQUENCE = "2013_05_28_drive_0000_sync"
FRAMES = 8


@pytest.fixture(scope="module")
def replica(tmp_path_factory):
    root = tmp_path_factory.mktemp("targetless") / "kitti360"
    assert convertkit(["synth", "kitti360", str(root), "--frames", str(FRAMES), "--seed", "0", "--scale", "0.5",
                       "--quiet"]) == 0
    return root


def truth(root, camera_name):
    """T_camK<-velo = inv(T_velo<-cam0 · inv(T_pose<-cam0) · T_pose<-camK) from the replica's files."""
    to_pose = read_transforms(root / "calibration" / "calib_cam_to_pose.txt")
    velo_from_cam0 = read_transforms(root / "calibration" / "calib_cam_to_velo.txt")[""]
    return np.linalg.inv(velo_from_cam0 @ np.linalg.inv(to_pose["image_00"]) @ to_pose[camera_name])


def perturbed(transform, rng, degrees=2.0, metres=0.10):
    """``transform`` turned by exactly ``degrees`` about a random axis and shifted by exactly ``metres``."""
    axis, shift = rng.normal(size=3), rng.normal(size=3)
    out = transform.copy()
    out[:3, :3] = Rotation.from_rotvec(np.radians(degrees) * axis / np.linalg.norm(axis)).as_matrix() @ out[:3, :3]
    out[:3, 3] += metres * shift / np.linalg.norm(shift)
    return out


def folders(root, camera_name):
    return (root / "data_3d_raw" / SEQUENCE / "velodyne_points" / "data",
            root / "data_2d_raw" / SEQUENCE / camera_name / "data_rgb")


def request_for(root, names, starts, objective="edges", scans=None, images=None):
    cameras = tuple(CameraInput(name, str(root / "calibration" / f"{name}.yaml"),
                                load_camera(root / "calibration" / f"{name}.yaml", tangential=False), start)
                    for name, start in zip(names, starts))
    frames = pair_frames([scans or folders(root, names[0])[0]],
                         [[images[i] if images else folders(root, name)[1]] for i, name in enumerate(names)])
    return ExtrinsicRequest(cameras, tuple(frames), objective=objective)


def errors(estimate, reference):
    return rotation_angle_deg(estimate, reference), float(np.linalg.norm(estimate[:3, 3] - reference[:3, 3]))


def error_vector(estimate, reference):
    """(6,) rotation error about the camera axes (deg) and translation error (m), as the std are reported."""
    turn = Rotation.from_matrix(estimate[:3, :3] @ reference[:3, :3].T).as_rotvec(degrees=True)
    return np.r_[turn, estimate[:3, 3] - reference[:3, 3]]


def test_replica_frames_pair_by_timestamp_as_by_stem(replica):
    """The replica's timestamps.txt (cameras triggered 48 ms after the scan) give the frames its file names give."""
    scans, images_02 = folders(replica, "image_02")
    _, images_03 = folders(replica, "image_03")
    frames, notes = pair_by_time([scans], [[images_02], [images_03]], 0.05)
    assert frames == pair_frames([scans], [[images_02], [images_03]]) and len(frames) == FRAMES and not notes
    with pytest.raises(UserError, match="no scan pairs with an image of camera 1 by timestamp within 40 ms"):
        pair_by_time([scans], [[images_02], [images_03]], 0.04)


def test_depth_edges_sit_on_the_silhouette_of_a_box():
    azimuth = np.radians(np.arange(-30, 30, 0.4))
    box = np.abs(azimuth) < np.radians(10.1)
    ranges = np.where(box, 5.0 / np.cos(azimuth), 12.0 / np.cos(azimuth))
    points = np.stack([ranges * np.cos(azimuth), ranges * np.sin(azimuth), np.zeros_like(azimuth)], 1)
    found = lidar_edges(points, np.full(len(points), 0.3))
    bearing = np.degrees(np.arctan2(found.points[:, 1], found.points[:, 0]))
    assert len(found.points) == 2
    np.testing.assert_allclose(np.sort(bearing), [-10.2, 10.2], atol=0.01)   # half-way between the samples
    np.testing.assert_allclose(found.points[:, 0], 5.0, atol=0.01)           # at the nearer (box) range


def test_rig_converges_from_two_degrees_and_ten_centimetres(replica):
    names = ("image_02", "image_03")
    references = [truth(replica, name) for name in names]
    rng = np.random.default_rng(7)
    starts = [perturbed(reference, rng) for reference in references]
    request = request_for(replica, names, starts)
    results = targetless.solve(request)
    for camera, reference in zip(targetless._load(request, False)[0], references):   # rays beyond 90 deg take part
        assert np.sum((camera.points @ reference[:3, :3].T + reference[:3, 3])[:, 2] < 0) > 100
    for result, reference, start in zip(results, references, starts):
        rotation, translation = errors(result.camera_from_lidar, reference)
        assert rotation <= 0.3 and translation <= 0.04, (rotation, translation)
        assert not result.notes
        assert np.all(result.rotation_std_deg > 0) and np.all(result.rotation_std_deg < 0.3)
        assert np.all(result.translation_std_m > 0) and np.all(result.translation_std_m < 0.03)
        assert len(result.per_frame) == FRAMES
        for frame in result.per_frame:   # every frame agrees better with the solution than with the start
            assert frame["edge_distance_px"] < frame["start_edge_distance_px"]
            assert frame["single_frame_rotation_deg"] < 1.0


def test_reported_std_covers_the_actual_error(replica):
    """The std against the simulator's truth over starts and frame subsets: every axis within 3 std, and the std
    not inflated (on average under 10 times the error).  The Jacobian estimate alone is 3-4 times too small."""
    ratios = []
    for seed, (name, subset) in enumerate((("image_02", slice(0, 6)), ("image_03", slice(2, 8)),
                                           ("image_02", slice(None)))):
        reference = truth(replica, name)
        request = request_for(replica, (name,), (perturbed(reference, np.random.default_rng(40 + seed)),))
        result, = targetless.solve(dataclasses.replace(request, frames=request.frames[subset]))
        error = error_vector(result.camera_from_lidar, reference)
        std = np.r_[result.rotation_std_deg, result.translation_std_m]
        assert np.all(np.abs(error) <= 3 * std), (name, error, std)
        ratios += [np.linalg.norm(std[:3]) / np.linalg.norm(error[:3]),
                   np.linalg.norm(std[3:]) / np.linalg.norm(error[3:])]
    assert np.mean(ratios) < 10, ratios


def test_mutual_information_objective_raises_the_mi_and_flags_what_it_misses(replica):
    reference = truth(replica, "image_03")
    start = perturbed(reference, np.random.default_rng(3))
    request = request_for(replica, ("image_03",), (start,), objective="mi")
    result, = targetless.solve(request)
    _, (appearance,) = targetless._load(request, True)
    model = request.cameras[0].model

    def information(transform):
        grey = sample(appearance.grey, appearance.frame, project(model, transform, appearance.points), np.nan)
        seen = np.isfinite(grey)
        return mutual_information(appearance.reflectance[seen], grey[seen])

    assert information(result.camera_from_lidar) > information(start) + 0.1
    rotation, translation = errors(result.camera_from_lidar, reference)
    assert rotation < 2.0
    # MI has a pitch / height trade-off on this drive: what misses the target must carry a note
    assert (rotation <= 0.3 and translation <= 0.03) or result.notes, (rotation, translation)


def test_command_line_refines_a_cad_guess(replica, tmp_path, capsys):
    reference = truth(replica, "image_02")
    start = perturbed(reference, np.random.default_rng(11))
    pose = np.linalg.inv(start)   # --init is the camera's pose in the LiDAR frame, Euler ZYX in degrees
    roll_pitch_yaw = Rotation.from_matrix(pose[:3, :3]).as_euler("ZYX", degrees=True)[::-1]
    init = ",".join(f"{value:.6f}" for value in [*pose[:3, 3], *roll_pitch_yaw])
    scans, images = folders(replica, "image_02")
    out = tmp_path / "out"
    assert main(["fit-extrinsics", "--method", "targetless", "--camera", str(replica / "calibration" / "image_02.yaml"),
                 "--radial-only", "--lidar", str(scans), "--images", str(images), f"--init={init}",
                 "--out", str(out)]) == 0
    document = json.loads((out / "extrinsics.json").read_text())
    rotation, translation = errors(np.array(document["camera_from_lidar"]["matrix"]), reference)
    assert rotation <= 0.3 and translation <= 0.04, (rotation, translation)
    assert document["method"] == "targetless" and len(document["cameras"][0]["per_frame"]) == FRAMES
    assert (out / "report.html").is_file() and list(out.glob("overlay_*.png"))
    assert "residual RMS" in capsys.readouterr().out
    code = main(["fit-extrinsics", "--method", "targetless", "--camera", str(replica / "calibration" / "image_02.yaml"),
                 "--lidar", str(scans), "--images", str(images), "--out", str(tmp_path / "no-init")])
    error = capsys.readouterr().err
    assert code == 2 and "targetless method needs --init for camera image_02" in error and len(error.splitlines()) == 1
    assert not (tmp_path / "no-init" / "extrinsics.json").exists()


def test_blank_images_are_reported_as_lacking_structure(replica, tmp_path):
    scans, images = folders(replica, "image_02")
    (tmp_path / "images").mkdir()
    for image in sorted(images.iterdir())[:3]:
        cv2.imwrite(str(tmp_path / "images" / image.name), np.full((700, 700, 3), 128, np.uint8))
    (tmp_path / "scans").mkdir()
    for image in sorted(images.iterdir())[:3]:
        shutil.copy(scans / f"{image.stem}.bin", tmp_path / "scans")
    start = perturbed(truth(replica, "image_02"), np.random.default_rng(0))
    with pytest.raises(UserError, match="image_02: the scene lacks structure"):
        targetless.solve(request_for(replica, ("image_02",), (start,), scans=tmp_path / "scans",
                                     images=[tmp_path / "images"]))


def test_ground_only_scans_are_reported_as_lacking_structure(replica, tmp_path):
    scans, images = folders(replica, "image_02")
    (tmp_path / "scans").mkdir()
    for scan in sorted(scans.iterdir()):
        records = np.fromfile(scan, "<f4").reshape(-1, 4)
        ground = records[records[:, 2] < -1.4].copy()   # the HDL-64E is 1.73 m above the road
        ground[:, 3] = 0.2
        ground.tofile(tmp_path / "scans" / scan.name)
    start = perturbed(truth(replica, "image_02"), np.random.default_rng(0))
    request = request_for(replica, ("image_02",), (start,), scans=tmp_path / "scans", images=[images])
    with pytest.raises(UserError, match="lacks structure"):
        targetless.solve(request)


def test_a_single_straight_edge_leaves_the_pose_undetermined():
    """Points on one vertical image line: sliding along it changes nothing, so the fit must refuse."""
    camera = Pinhole(fx=300.0, fy=300.0, cx=100.0, cy=100.0, width=200, height=200)
    mask = np.zeros((200, 200), bool)
    mask[:, 100] = True
    rng = np.random.default_rng(0)
    depth = rng.uniform(3, 8, 400)
    points = np.stack([np.zeros(400), rng.uniform(-0.3, 0.3, 400) * depth, depth], 1)   # camera frame = LiDAR
    data = targetless.CameraData(camera, np.eye(4), points, np.ones(400), np.zeros(400, int),
                                 distance_map(mask)[None], ("0",))
    with pytest.raises(UserError, match="line: the edges leave a direction of the pose undetermined"):
        targetless.refine([data], ["line"])
