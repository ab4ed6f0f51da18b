"""Fisheye3DOD replica -> nuScenes store, against the simulator's ground truth and the stock devkit."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from converters_store import devkit_verdict, ground_truth_submission, present_classes, records_of, tables, to_sensor
from pyquaternion import Quaternion

import calibkit
import eval as evaluation
from converters.cli import main as convertkit

VERSION = "v1.0-fisheye3dod"
RANGES = {"Car": 48, "Van": 48, "Truck": 48, "Bus": 48, "Pedestrian": 36, "Cyclist": 42}   # the FDS protocol
CHANNELS = {"CAM_FRONT": "fisheye_camera_front", "CAM_LEFT": "fisheye_camera_left",
            "CAM_RIGHT": "fisheye_camera_right", "CAM_BACK": "fisheye_camera_rear"}


def frame_of(t: dict, sample_token: str) -> str:
    sd = records_of(t, "LIDAR_TOP")[sample_token][0]
    return sd["filename"].rsplit("__", 1)[1].split(".")[0]


def test_boxes_in_lidar_frame_equal_simulator_ground_truth(fisheye3dod_replica, fisheye3dod_store):
    t = tables(fisheye3dod_store, VERSION)
    truth = json.loads((fisheye3dod_replica / "synthetic_ground_truth.json").read_text())
    lidar = records_of(t, "LIDAR_TOP")
    categories = {c["token"]: c["name"] for c in t["category"]}
    instance_class = {i["token"]: categories[i["category_token"]] for i in t["instance"]}
    by_frame = {frame_of(t, s["token"]): s["token"] for s in t["sample"]}
    assert sorted(by_frame) == sorted(f["frame_id"] for f in truth["frames"])
    compared = 0
    for frame in truth["frames"]:
        token = by_frame[frame["frame_id"]]
        _, pose, calibration = lidar[token]
        np.testing.assert_allclose(Quaternion(pose["rotation"]).rotation_matrix,
                                   np.array(frame["pose_world_from_lidar"])[:3, :3], atol=1e-6)
        stored = [a for a in t["sample_annotation"] if a["sample_token"] == token]
        assert len(stored) == len(frame["boxes"]) > 0
        for box in frame["boxes"]:
            x, y, z, length, width, height, yaw = box["bounding_box"]
            matches = [a for a in stored if np.abs(to_sensor(a["translation"], a["rotation"], pose, calibration)[0]
                                                   - [x, y, z]).max() < 1e-6]
            assert len(matches) == 1
            annotation = matches[0]
            _, rotation = to_sensor(annotation["translation"], annotation["rotation"], pose, calibration)
            assert abs(math.remainder(rotation.yaw_pitch_roll[0] - yaw, 2 * math.pi)) < 1e-6
            assert abs(rotation.yaw_pitch_roll[1]) < 1e-9 and abs(rotation.yaw_pitch_roll[2]) < 1e-9
            np.testing.assert_allclose(annotation["size"], [width, length, height], rtol=0, atol=1e-9)
            assert annotation["num_lidar_pts"] == box["num_lidar_pts"]
            assert instance_class[annotation["instance_token"]] == box["class"]
            compared += 1
    assert compared > 20


def test_camera_extrinsics_and_model_equal_the_simulator_rig(fisheye3dod_replica, fisheye3dod_store):
    """The stored camera pose and OCam model project box centres exactly like the simulator's own rig."""
    t = tables(fisheye3dod_store, VERSION)
    truth = json.loads((fisheye3dod_replica / "synthetic_ground_truth.json").read_text())
    reference = calibkit.camera_from_dict(truth["calibration"]["camera"])
    landed = 0
    for channel, name in CHANNELS.items():
        lidar_from_camera = np.array(truth["calibration"]["lidar_from_camera"][name])
        for token, (sd, pose, cs) in records_of(t, channel).items():
            np.testing.assert_allclose(Quaternion(cs["rotation"]).rotation_matrix, lidar_from_camera[:3, :3],
                                       atol=2e-6)
            np.testing.assert_allclose(cs["translation"], lidar_from_camera[:3, 3], atol=2e-5)
            camera = calibkit.camera_from_dict(cs["camera_model"])
            frame = next(f for f in truth["frames"] if f["frame_id"] == frame_of(t, token))
            centres = np.array([b["bounding_box"][:3] for b in frame["boxes"]])
            in_camera = (centres - lidar_from_camera[:3, 3]) @ lidar_from_camera[:3, :3]
            expected, valid = reference.project(in_camera)
            stored = np.array([to_sensor(a["translation"], [1, 0, 0, 0], pose, cs)[0]
                               for a in t["sample_annotation"] if a["sample_token"] == token])
            order = [int(np.argmin(np.abs(stored - c).sum(1))) for c in in_camera]
            uv, stored_valid = camera.project(stored[order])
            assert np.array_equal(valid, stored_valid)
            np.testing.assert_allclose(uv[valid], expected[valid], atol=5e-3)
            landed += int(valid.sum())
            assert (sd["width"], sd["height"]) == (reference.width, reference.height)
    assert landed > 10


def test_devkit_loads_the_store_and_both_evaluations_give_map_one(fisheye3dod_store):
    t = tables(fisheye3dod_store, VERSION)
    names = [s["name"] for s in t["scene"]]
    assert t["splits"] == {"fisheye3dod_train": [n for n in names if n.startswith("fisheye3dod-train-")],
                           "fisheye3dod_val": [n for n in names if n.startswith("fisheye3dod-val-")]}
    assert len(names) == 2
    for split in ("fisheye3dod_train", "fisheye3dod_val"):
        devkit_submission = ground_truth_submission(t, split, 1, RANGES)   # the devkit always drops GT without points
        answer = devkit_verdict(fisheye3dod_store, VERSION, split, devkit_submission, RANGES, [])
        assert answer["tables"] == {name: len(t[name]) for name in answer["tables"]}
        assert all(s["channels"] == ["CAM_BACK", "CAM_FRONT", "CAM_LEFT", "CAM_RIGHT", "LIDAR_TOP"]
                   for s in answer["samples"])
        assert answer["metrics"]["mean_ap"] == pytest.approx(1.0, abs=1e-12)
        submission = ground_truth_submission(t, split, 0, RANGES)          # FDS has no point filter
        classes = present_classes(submission)
        ours = evaluation.evaluate(fisheye3dod_store, submission, preset="fisheye3dod", split=split,
                                   config={"class_range": {c: RANGES[c] for c in classes}})
        assert ours.mean_ap == pytest.approx(1.0, abs=1e-12)


def test_rerun_is_byte_identical(fisheye3dod_replica, fisheye3dod_store, tmp_path):
    assert convertkit(["fisheye3dod", str(fisheye3dod_replica), str(tmp_path / "again"), "--quiet"]) == 0
    for path in sorted((fisheye3dod_store / VERSION).iterdir()):
        assert (tmp_path / "again" / VERSION / path.name).read_bytes() == path.read_bytes()
