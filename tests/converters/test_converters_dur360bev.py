"""Dur360BEV replica -> nuScenes store, against the simulator's ground truth, its image packing and the devkit."""
from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pytest
from converters_store import devkit_verdict, ground_truth_submission, present_classes, records_of, tables, to_sensor
from pyquaternion import Quaternion

import calibkit
from calibkit.dur360bev_rig import nominal_camera_from_lidar
import eval as evaluation
from converters.cli import main as convertkit
from converters.synth.dur360bev import pack_dual_fisheye

VERSION = "v1.0-dur360bev"
RANGES = {"car": 50, "cyclist": 40, "pedestrian": 40}   # the dur360bev evaluation preset
CLASS_OF = {"Car": "car", "Bus": "car", "Truck": "car", "Pedestrian": "pedestrian", "Cyclist": "cyclist"}
LABEL_PRECISION = 5e-5 + 1e-6   # labels/data/*.txt hold 4 decimals; the ground truth 6
LENS_OF = {"CAM_FRONT": "front", "CAM_BACK": "rear"}


def stem_of(t: dict, sample_token: str) -> str:
    return records_of(t, "LIDAR_TOP")[sample_token][0]["filename"].rsplit("__", 1)[1].split(".")[0]


def test_boxes_in_lidar_frame_equal_simulator_ground_truth(dur360bev_replica, dur360bev_store):
    t = tables(dur360bev_store, VERSION)
    truth = json.loads((dur360bev_replica / "synthetic_ground_truth.json").read_text())
    lidar = records_of(t, "LIDAR_TOP")
    categories = {c["token"]: c["name"] for c in t["category"]}
    instance_class = {i["token"]: categories[i["category_token"]] for i in t["instance"]}
    by_stem = {stem_of(t, s["token"]): s["token"] for s in t["sample"]}
    assert sorted(by_stem) == [f["stem"] for f in truth["frames"]]
    compared = 0
    for frame in truth["frames"]:
        _, pose, calibration = lidar[by_stem[frame["stem"]]]
        stored = [a for a in t["sample_annotation"] if a["sample_token"] == by_stem[frame["stem"]]]
        assert len(stored) == len(frame["boxes"]) > 0
        for box in frame["boxes"]:
            found = [(a, *to_sensor(a["translation"], a["rotation"], pose, calibration)) for a in stored]
            found = [f for f in found if np.abs(f[1] - box["center_lidar"]).max() <= LABEL_PRECISION]
            assert len(found) == 1
            annotation, _, rotation = found[0]
            assert abs(math.remainder(rotation.yaw_pitch_roll[0] - box["yaw_lidar"], 2 * math.pi)) < 1e-6
            width, length, height = annotation["size"]
            np.testing.assert_allclose([length, width, height], box["size_lwh"], atol=LABEL_PRECISION)
            assert abs(annotation["num_lidar_pts"] - box["num_lidar_pts"]) <= 0.02 * box["num_lidar_pts"] + 1
            assert instance_class[annotation["instance_token"]] == CLASS_OF[box["type"]]
            compared += 1
    assert compared > 20


def test_hemisphere_images_and_cameras(dur360bev_replica, dur360bev_store):
    """The two stored images re-packed by the simulator give the source frame; without a calibration the stored
    model is the ideal 203° lens and the pose the official assumption (co-located, axis-aligned), which projects box
    centres within the simulated mounting error (~1°, 6 cm) of the true lenses."""
    t = tables(dur360bev_store, VERSION)
    truth = json.loads((dur360bev_replica / "synthetic_ground_truth.json").read_text())
    reference = calibkit.camera_from_dict(truth["calibration"]["lens"])
    front, back = records_of(t, "CAM_FRONT"), records_of(t, "CAM_BACK")
    landed = 0
    for token, (sd_front, pose, cs_front) in front.items():
        sd_back, _, cs_back = back[token]
        images = [cv2.imread(str(dur360bev_store / sd["filename"])) for sd in (sd_back, sd_front)]
        source = cv2.imread(str(dur360bev_replica / "image" / "data" / f"{stem_of(t, token)}.png"))
        np.testing.assert_array_equal(pack_dual_fisheye(*images), source)
        frame = next(f for f in truth["frames"] if f["stem"] == stem_of(t, token))
        centres = np.array([b["center_lidar"] for b in frame["boxes"]])
        for channel, cs in (("CAM_FRONT", cs_front), ("CAM_BACK", cs_back)):
            assert cs["camera_model"]["source"].startswith("ideal equidistant 203 deg")
            np.testing.assert_allclose(Quaternion(cs["rotation"]).rotation_matrix,
                                       np.linalg.inv(nominal_camera_from_lidar(channel))[:3, :3], atol=1e-12)
            assert cs["translation"] == [0.0, 0.0, 0.0]
            lidar_from_lens = np.array(truth["calibration"]["lidar_from_lens"][LENS_OF[channel]])
            expected, valid = reference.project((centres - lidar_from_lens[:3, 3]) @ lidar_from_lens[:3, :3])
            camera = calibkit.camera_from_dict(cs["camera_model"])
            assert camera == reference
            q = Quaternion(cs["rotation"])
            uv, stored_valid = camera.project(np.array([q.inverse.rotate(c - cs["translation"]) for c in centres]))
            both = valid & stored_valid & (np.linalg.norm(centres, axis=1) > 5)
            offset = np.linalg.norm(uv[both] - expected[both], axis=1)
            pixels_per_degree = camera.width / 203.0
            assert 0.2 * pixels_per_degree < np.median(offset) < 3 * pixels_per_degree
            landed += int(both.sum())
    assert landed > 10


def test_devkit_loads_the_store_and_both_evaluations_give_map_one(dur360bev_store):
    t = tables(dur360bev_store, VERSION)
    assert sorted(t["splits"]) == ["dur360bev_test", "dur360bev_train"]
    submission = ground_truth_submission(t, "dur360bev_train", 1, RANGES)
    assert len(present_classes(submission)) >= 2
    answer = devkit_verdict(dur360bev_store, VERSION, "dur360bev_train", submission, RANGES, [])
    assert answer["tables"] == {name: len(t[name]) for name in answer["tables"]}
    assert all(s["channels"] == ["CAM_BACK", "CAM_FRONT", "LIDAR_TOP"] for s in answer["samples"])
    assert answer["metrics"]["mean_ap"] == pytest.approx(1.0, abs=1e-12)
    ours = evaluation.evaluate(dur360bev_store, submission, preset="dur360bev", split="dur360bev_train",
                               config={"class_range": {c: RANGES[c] for c in present_classes(submission)}})
    assert ours.mean_ap == pytest.approx(1.0, abs=1e-12)


def test_fitted_calibration_replaces_the_ideal_model(dur360bev_replica, dur360bev_store, tmp_path, capsys):
    fitted = calibkit.OCam.equidistant(160, 160, 195.0)
    fitted.save(tmp_path / "calib_results.txt")
    out = tmp_path / "store"
    assert convertkit(["dur360bev", str(dur360bev_replica), str(out), "--quiet", "--calibration",
                       str(tmp_path / "calib_results.txt")]) == 0
    for cs in tables(out, VERSION)["calibrated_sensor"]:
        if "camera_model" in cs:
            assert calibkit.camera_from_dict(cs["camera_model"]) == calibkit.load_camera(tmp_path / "calib_results.txt")
            assert cs["camera_model"]["source"] == "calib_results.txt"
    calibkit.OCam.equidistant(200, 200, 195.0).save(tmp_path / "wrong.txt")
    assert convertkit(["dur360bev", str(dur360bev_replica), str(tmp_path / "bad"), "--quiet", "--calibration",
                       str(tmp_path / "wrong.txt")]) == 2
    assert "wrong.txt: calibration is for 200x200 images" in capsys.readouterr().err


def test_rerun_is_byte_identical(dur360bev_replica, dur360bev_store, tmp_path):
    assert convertkit(["dur360bev", str(dur360bev_replica), str(tmp_path / "again"), "--quiet", "--workers", "2"]) == 0
    for path in sorted(p for p in dur360bev_store.rglob("*") if p.is_file()):
        assert (tmp_path / "again" / path.relative_to(dur360bev_store)).read_bytes() == path.read_bytes()


def test_hemispheres_of_another_size_within_a_scene_stop(dur360bev_replica, tmp_path, capsys):
    root = tmp_path / "source"
    shutil.copytree(dur360bev_replica, root)
    frames = sorted((root / "image" / "data").glob("*.png"))
    half = cv2.imread(str(frames[1]), cv2.IMREAD_COLOR)
    cv2.imwrite(str(frames[1]), cv2.resize(half, (half.shape[1] // 2, half.shape[0] // 2)))
    assert convertkit(["dur360bev", str(root), str(tmp_path / "store"), "--quiet", "--workers", "2"]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "the scene's first frame has" in message
    assert str(root / "image" / "data") in message
    assert not (tmp_path / "store" / VERSION).exists()
