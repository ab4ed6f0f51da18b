"""calibkit fill-dur360bev on a Dur360BEV replica and its board set, read back by convertkit dur360bev."""
from __future__ import annotations

import json

import numpy as np
import pytest

import calibkit
from calibkit.cli import main as calibkit_main
from calibkit.dur360bev_rig import nominal_camera_from_lidar
from calibkit.extrinsics.rigid import rotation_angle_deg
from converters.cli import main as convertkit

CHANNEL_OF_LENS = {"front": "CAM_FRONT", "rear": "CAM_BACK"}   # synthetic_ground_truth.json's lens names


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    root = tmp_path_factory.mktemp("fill")
    assert convertkit(["synth", "dur360bev", str(root / "dataset"), "--frames", "10", "--seed", "2", "--quiet"]) == 0
    truth = json.loads((root / "dataset" / "synthetic_ground_truth.json").read_text())["calibration"]
    lens_file = root / "lens.json"
    calibkit.camera_from_dict(truth["lens"]).save(lens_file)
    assert calibkit_main(["synth-board", str(lens_file), str(root / "boards"), "--views", "8", "--pattern", "9x6",
                          "--square", "0.05", "--seed", "0", "--dual-fisheye"]) == 0
    assert calibkit_main(["fill-dur360bev", str(root / "dataset"), "--boards", str(root / "boards"), "--pattern",
                          "9x6", "--square", "0.05", "--frames", "10", "--out", str(root / "calib.json")]) == 0
    return root, truth, json.loads((root / "calib.json").read_text())


def test_fill_recovers_lenses_and_lidar_extrinsics(filled):
    _, truth, document = filled
    lens = calibkit.camera_from_dict(truth["lens"])
    for name, channel in CHANNEL_OF_LENS.items():
        record = document["cameras"][channel]
        fitted = calibkit.camera_from_dict({k: v for k, v in record["camera_model"].items() if k != "type"})
        assert np.hypot(fitted.xc - lens.xc, fitted.yc - lens.yc) < 0.3
        assert "fit-ocam" in record["intrinsics_source"]
        camera_from_lidar = np.linalg.inv(np.array(truth["lidar_from_lens"][name]))
        fitted_transform = np.array(record["camera_from_lidar"]["matrix"])
        # the replica's camera is mounted ~1 deg and 6 cm away from the official assumption; targetless on 10
        # frames with lenses fitted from 4-5 views each recovers it (the 0.3 deg is for 20 frames)
        assumed = nominal_camera_from_lidar(channel)
        assert rotation_angle_deg(assumed, camera_from_lidar) > 0.8
        assert rotation_angle_deg(fitted_transform, camera_from_lidar) < 0.4
        assert np.linalg.norm(fitted_transform[:3, 3] - camera_from_lidar[:3, 3]) < 0.03
        assert "targetless" in record["extrinsics_source"]
        np.testing.assert_allclose(np.array(record["lidar_from_camera"]["matrix"]) @ fitted_transform, np.eye(4),
                                   atol=1e-9)


def test_converter_reads_the_filled_calibration(filled, tmp_path):
    root, _, document = filled
    store = tmp_path / "store"
    assert convertkit(["dur360bev", str(root / "dataset"), str(store), "--calibration", str(root / "calib.json"),
                       "--quiet"]) == 0
    rows = json.loads(next(store.glob("v1.0-*/calibrated_sensor.json")).read_text())
    sensors = {s["token"]: s["channel"] for s in json.loads(next(store.glob("v1.0-*/sensor.json")).read_text())}
    seen = set()
    for row in rows:
        channel = sensors[row["sensor_token"]]
        if channel not in document["cameras"]:
            continue
        seen.add(channel)
        record = document["cameras"][channel]
        lidar_from_camera = np.array(record["lidar_from_camera"]["matrix"])
        np.testing.assert_allclose(row["translation"], lidar_from_camera[:3, 3], atol=1e-9)
        from pyquaternion import Quaternion
        np.testing.assert_allclose(Quaternion(row["rotation"]).rotation_matrix, lidar_from_camera[:3, :3],
                                   atol=1e-9)
        assert row["camera_model"]["parameters"] == record["camera_model"]["parameters"]
    assert seen == set(CHANNEL_OF_LENS.values())


def test_bad_calibration_file_is_one_line(filled, tmp_path, capsys):
    root, _, document = filled
    broken = json.loads(json.dumps(document))
    del broken["cameras"]["CAM_BACK"]["lidar_from_camera"]
    (tmp_path / "broken.json").write_text(json.dumps(broken))
    assert convertkit(["dur360bev", str(root / "dataset"), str(tmp_path / "store"), "--calibration",
                       str(tmp_path / "broken.json"), "--quiet"]) == 2
    assert "cameras.CAM_BACK" in capsys.readouterr().err
    assert calibkit_main(["fill-dur360bev", str(tmp_path), "--out", str(tmp_path / "x.json")]) == 2
    assert "no dual-fisheye PNG frames" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
