"""KITTI-360 replica -> nuScenes store, end to end, against the simulator's ground truth, the stock devkit and
kitti360scripts' own fisheye projection."""
from __future__ import annotations

import json
import io
import math
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from converters_store import (PlainDataUnpickler, devkit_verdict, ground_truth_submission, present_classes,
                              records_of, to_sensor)
from converters_store import tables as read_tables
from devkit_oracle import run_oracle
from pyquaternion import Quaternion

import calibkit
from converters.cli import main as convertkit
import eval as evaluation

VERSION = "v1.0-kitti360"
RANGES = {"car": 50, "truck": 50, "trailer": 50, "bus": 50, "bicycle": 40, "motorcycle": 40, "pedestrian": 40,
          "pole": 30, "object": 30, "traffic_sign": 40}   # the kitti360 evaluation preset
SEQUENCE = "2013_05_28_drive_0000_sync"
# kittiId -> class (docs/store-format.md §4.5) and FishBEVOD's static point thresholds ("more than N", §4.4),
# restated here.
CLASS_OF = {13: "car", 36: "car", 14: "truck", 15: "trailer", 16: "trailer", 34: "bus", 33: "bus", 18: "bicycle",
            17: "motorcycle", 19: "pedestrian", 20: "pedestrian", 21: "pole", 22: "pole", 26: "object", 28: "object",
            27: "object", 25: "object", 6: "object", 37: "object", 24: "traffic_sign"}
MORE_THAN = {"traffic sign": 1, "lamp": 1, "smallpole": 1, "trash bin": 2, "box": 2, "person": 2, "rider": 2,
             "motorcycle": 2, "bicycle": 2}
FISHBEVOD_ATTRIBUTES = ["dynamic.static", "dynamic.dynamic", "category.stuff", "category.instance"]


def tables(store: Path) -> dict:
    return read_tables(store, VERSION)


def lidar_records(t: dict) -> dict:
    return records_of(t, "LIDAR_TOP")


def world_counts(replica: Path, truth: dict, frame: dict) -> list[tuple[int, int]]:
    """Scan points inside each simulator box, counted in the world frame with upright boxes (the simulator's own
    count treats the boxes as upright in the slightly tilted LiDAR frame): (at least, at most) for boxes shrunk and
    grown by the XML's precision (ground points lie on the box bottoms)."""
    scan = np.fromfile(replica / "data_3d_raw" / SEQUENCE / "velodyne_points" / "data" / f"{frame['frame']:010d}.bin",
                       dtype="<f4").reshape(-1, 4)[:, :3].astype(np.float64)
    world_from_velo = np.array(frame["pose_world_from_imu"]) @ np.array(truth["calibration"]["pose_from_velodyne"])
    points = scan @ world_from_velo[:3, :3].T + world_from_velo[:3, 3]
    counts = []
    for box in frame["boxes"]:
        offset = points - box["center_world"]
        c, s = math.cos(box["yaw_world"]), math.sin(box["yaw_world"])
        local = np.stack([c * offset[:, 0] + s * offset[:, 1], -s * offset[:, 0] + c * offset[:, 1], offset[:, 2]], 1)
        half = np.array(box["size_lwh"]) / 2
        counts.append(tuple(int(np.all(np.abs(local) <= half + margin, axis=1).sum()) for margin in (-1e-4, 1e-4)))
    return counts


def expected_boxes(replica: Path, truth: dict, frame: dict) -> list[tuple[dict, tuple[int, int]]]:
    """(simulator box, point count) a correct converter assigns to the frame: dynamic boxes always, static ones
    with more points than the threshold."""
    out = []
    for box, count in zip(frame["boxes"], world_counts(replica, truth, frame)):
        if box["semanticId"] not in CLASS_OF:
            continue
        threshold = MORE_THAN.get(box["label"], 3)
        assert not count[0] <= threshold < count[1], "ambiguous test case"
        if box["dynamic"] or count[0] > threshold:
            out.append((box, count))
    return out


def test_boxes_in_lidar_frame_equal_simulator_ground_truth(kitti360_replica, kitti360_store):
    t = tables(kitti360_store)
    truth = json.loads((kitti360_replica / "synthetic_ground_truth.json").read_text())
    lidar = lidar_records(t)
    by_time = {s["timestamp"]: s["token"] for s in t["sample"]}
    categories = {c["token"]: c["name"] for c in t["category"]}
    instance_class = {i["token"]: categories[i["category_token"]] for i in t["instance"]}
    attributes = {a["token"]: a["name"] for a in t["attribute"]}
    assert len(t["sample"]) == len(truth["frames"])
    compared = 0
    for frame in truth["frames"]:
        token = by_time[frame["timestamp_ns"] // 1000]
        _, pose, calibration = lidar[token]
        stored = [a for a in t["sample_annotation"] if a["sample_token"] == token]
        expected = expected_boxes(kitti360_replica, truth, frame)
        assert len(stored) == len(expected) > 0
        for box, count in expected:
            centre = np.array(box["center_velodyne"])
            found = []
            for annotation in stored:
                position, rotation = to_sensor(annotation["translation"], annotation["rotation"], pose, calibration)
                if np.abs(position - centre).max() < 1e-3:
                    found.append((annotation, position, rotation))
            assert len(found) == 1, box
            annotation, position, rotation = found[0]
            # The XML stores 9 significant digits (%.8e): ~1e-5 m at world coordinates of ~4000 m; plus the
            # ground truth's own 1e-6 rounding.
            tolerance = 1e-6 + 5e-9 * np.abs(box["center_world"]).max() * 2
            np.testing.assert_allclose(position, centre, rtol=0, atol=tolerance)
            np.testing.assert_allclose(annotation["translation"], box["center_world"], rtol=0, atol=tolerance)
            global_yaw = Quaternion(annotation["rotation"]).yaw_pitch_roll[0]
            assert abs(math.remainder(global_yaw - box["yaw_world"], 2 * math.pi)) < 2e-6
            # The simulator's LiDAR-frame yaw adds the yaw of the (slightly tilted) world->LiDAR rotation.
            world_to_lidar = (rotation * Quaternion(annotation["rotation"]).inverse).rotation_matrix
            lidar_yaw = global_yaw + math.atan2(world_to_lidar[1, 0], world_to_lidar[0, 0])
            assert abs(math.remainder(lidar_yaw - box["yaw_velodyne"], 2 * math.pi)) < 2e-6
            width, length, height = annotation["size"]
            np.testing.assert_allclose([length, width, height], box["size_lwh"], rtol=0, atol=2e-6)
            assert count[0] <= annotation["num_lidar_pts"] <= count[1]
            assert instance_class[annotation["instance_token"]] == CLASS_OF[box["semanticId"]]
            assert [attributes[a] for a in annotation["attribute_tokens"]] == \
                [FISHBEVOD_ATTRIBUTES[int(box["dynamic"])]]
            compared += 1
    assert compared > 50


def test_store_structure_frames_and_lidar_files(kitti360_replica, kitti360_store):
    t = tables(kitti360_store)
    assert sorted(t) == sorted(["attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map",
                                "sample", "sample_annotation", "sample_data", "scene", "sensor", "visibility",
                                "splits"])
    assert t["splits"] == {"kitti360_train": ["kitti360-0000-0000000000-0000000001"],
                           "kitti360_val": ["kitti360-0000-0000000002-0000000003"]}
    truth = json.loads((kitti360_replica / "synthetic_ground_truth.json").read_text())
    # docs/store-format.md §3.1, §4.3: ego = FLU at the IMU; T_global<-ego = poses[f] * diag(1, -1, -1).
    for frame in truth["frames"]:
        sd, pose, calibration = lidar_records(t)[next(s["token"] for s in t["sample"]
                                                      if s["timestamp"] == frame["timestamp_ns"] // 1000)]
        world_from_imu = np.array(frame["pose_world_from_imu"])
        np.testing.assert_allclose(Quaternion(pose["rotation"]).rotation_matrix,
                                   world_from_imu[:3, :3] @ np.diag([1.0, -1.0, -1.0]), atol=1e-8)
        np.testing.assert_allclose(pose["translation"], world_from_imu[:3, 3], atol=1e-8)
        stored = np.fromfile(kitti360_store / sd["filename"], dtype="<f4").reshape(-1, 5)
        source = np.fromfile(kitti360_replica / "data_3d_raw" / SEQUENCE / "velodyne_points" / "data" /
                             f"{frame['frame']:010d}.bin", dtype="<f4").reshape(-1, 4)
        np.testing.assert_array_equal(stored[:, :4], source)
        assert np.all(stored[:, 4] == 0)
    # LiDAR mounting: F * T_pose<-velo with the matrix of docs/store-format.md §4.3 (6 decimals).
    pose_from_velo = np.array([[0.999929, 0.005774, 0.010418, 0.771049], [0.005805, -0.999979, -0.002953, 0.298541],
                               [0.010400, 0.003014, -0.999941, -0.836280]])
    expected = np.diag([1.0, -1.0, -1.0]) @ pose_from_velo
    np.testing.assert_allclose(calibration["translation"], expected[:, 3], atol=2e-6)
    np.testing.assert_allclose(Quaternion(calibration["rotation"]).rotation_matrix, expected[:, :3], atol=2e-6)
    for map_record in t["map"]:
        assert (kitti360_store / map_record["filename"]).is_file()
    for sd in t["sample_data"]:
        path = kitti360_store / sd["filename"]
        assert path.is_file()
        if sd["fileformat"] == "png":
            assert path.is_symlink() and path.resolve().is_relative_to(kitti360_replica.resolve())


def test_devkit_loads_the_store_and_its_evaluation_gives_map_one(kitti360_store):
    t = tables(kitti360_store)
    submission = ground_truth_submission(t, "kitti360_val", 1, RANGES)
    present = present_classes(submission)
    assert len(present) >= 5
    answer = devkit_verdict(kitti360_store, VERSION, "kitti360_val", submission, RANGES, FISHBEVOD_ATTRIBUTES)
    assert answer["tables"] == {name: len(t[name]) for name in answer["tables"]}
    assert len(answer["samples"]) == len(t["sample"])
    for sample in answer["samples"]:
        assert sample["channels"] == ["CAM_LEFT", "CAM_RIGHT", "LIDAR_TOP"]
        assert sample["lidar_points"] > 1000
    assert answer["metrics"]["mean_ap"] == pytest.approx(1.0, abs=1e-12)
    ours = evaluation.evaluate(kitti360_store, submission, preset="kitti360", split="kitti360_val",
                               config={"class_range": {c: RANGES[c] for c in present}})
    assert ours.mean_ap == pytest.approx(1.0, abs=1e-12)


@pytest.fixture
def official_fisheye(monkeypatch):
    """kitti360scripts' CameraFisheye (calibration + poses of a replica); PyYAML 6 needs the safe loader."""
    from kitti360scripts.helpers import project

    original_load = yaml.load
    monkeypatch.setattr(yaml, "load", lambda text, Loader=yaml.SafeLoader: original_load(text, Loader))
    return lambda root, cam_id: project.CameraFisheye(str(root), SEQUENCE, cam_id)


@pytest.mark.parametrize("channel, cam_id", [("CAM_LEFT", 2), ("CAM_RIGHT", 3)])
def test_stored_camera_model_projects_like_kitti360scripts(kitti360_replica, kitti360_store, official_fisheye,
                                                           channel, cam_id):
    """Box centres projected with the stored camera_model and extrinsics land where the official devkit puts them."""
    t = tables(kitti360_store)
    official = official_fisheye(kitti360_replica, cam_id)
    sensors = {s["token"]: s["channel"] for s in t["sensor"]}
    calibrated = {c["token"]: c for c in t["calibrated_sensor"]}
    poses = {p["token"]: p for p in t["ego_pose"]}
    landed = 0
    for sd in t["sample_data"]:
        cs = calibrated[sd["calibrated_sensor_token"]]
        if sensors[cs["sensor_token"]] != channel:
            continue
        camera = calibkit.camera_from_dict(cs["camera_model"])
        assert (camera.width, camera.height) == (sd["width"], sd["height"])
        frame = int(Path(sd["filename"]).stem.rsplit("__", 1)[1])
        centres = np.array([a["translation"] for a in t["sample_annotation"]
                            if a["sample_token"] == sd["sample_token"]])
        in_camera = np.array([to_sensor(c, [1, 0, 0, 0], poses[sd["ego_pose_token"]], cs)[0] for c in centres])
        uv, valid = camera.project(in_camera)
        (u, v), depth = official.project_vertices(centres, frame)
        front = (depth > 0) & valid
        np.testing.assert_allclose(uv[front], np.stack([u, v], 1)[front], rtol=0, atol=1e-6)
        inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
        landed += int(inside.sum())
    assert landed > 10


def test_the_devkit_bridge_lets_the_stock_devkit_render_and_read_a_custom_split(kitti360_store, tmp_path):
    """Without ``eval.devkit_bridge`` the stock devkit fails on the store (KeyError on a class name when rendering,
    ValueError for the custom split in ``load_gt``); with it, it renders and reads the split's boxes, which are the
    store's own annotations of that split, class by class."""
    answer = run_oracle(Path(__file__).parent / "oracle" / "devkit_bridge_check.py",
                        {"dataroot": str(kitti360_store), "version": VERSION, "split": "kitti360_val",
                         "out": str(tmp_path)})
    assert answer["stock_render_error"].startswith("KeyError") and "kitti360_val" in answer["stock_load_gt_error"]
    t = read_tables(kitti360_store, VERSION)
    categories = {c["token"]: c["name"] for c in t["category"]}
    instance_class = {i["token"]: categories[i["category_token"]] for i in t["instance"]}
    scenes = {s["token"] for s in t["scene"] if s["name"] in t["splits"]["kitti360_val"]}
    samples = {s["token"] for s in t["sample"] if s["scene_token"] in scenes}
    expected = Counter(instance_class[a["instance_token"]] for a in t["sample_annotation"] if a["sample_token"] in samples)
    assert answer["ground_truth"] == dict(expected) and sum(expected.values()) > 0
    assert answer["classes"] == [c["name"] for c in t["category"]]
    for path in answer["rendered"]:
        image = cv2.imread(path)
        assert image is not None and image.std() > 10, path


@pytest.fixture(scope="module")
def subsampled(tmp_path_factory):
    """A 6-frame replica (train 0-2, val 3-5) converted with and without ``--subsample 2``: frame 1 is a sweep."""
    root = tmp_path_factory.mktemp("subsampled")
    assert convertkit(["synth", "kitti360", str(root / "replica"), "--frames", "6", "--seed", "5", "--scale", "0.25",
                       "--quiet"]) == 0
    for name, extra in (("every", []), ("sub2", ["--subsample", "2"])):
        assert convertkit(["kitti360", str(root / "replica"), str(root / name), "--quiet", *extra]) == 0
    return root


def test_subsampled_frames_are_kept_as_lidar_sweeps(subsampled):
    """The dropped frame's scan becomes a non-key-frame LIDAR_TOP reading of the next sample, byte for byte the
    scan the unsubsampled store keeps as a sample; the stock devkit's multi-sweep loader reads it and moves it into
    the key frame exactly as the infos' sweep transform does."""
    assert convertkit(["check", str(subsampled / "sub2")]) == 0
    t = read_tables(subsampled / "sub2", VERSION)
    lidar = [sd for sd in t["sample_data"] if sd["filename"].startswith(("samples/LIDAR_TOP", "sweeps/LIDAR_TOP"))]
    (sweep,) = [sd for sd in lidar if not sd["is_key_frame"]]
    assert sweep["filename"].startswith("sweeps/LIDAR_TOP/") and sweep["filename"].endswith("0000000001.pcd.bin")
    name = sweep["filename"].split("/")[-1]
    assert (subsampled / "sub2" / sweep["filename"]).read_bytes() == \
        (subsampled / "every" / "samples" / "LIDAR_TOP" / name).read_bytes()
    following = next(sd for sd in lidar if sd["prev"] == sweep["token"])
    assert following["is_key_frame"] and following["sample_token"] == sweep["sample_token"]
    assert following["filename"].endswith("0000000002.pcd.bin") and len(t["sample"]) == 5
    # the devkit reads the sweep into the key frame; the 1.x infos carry the same transform
    answer = run_oracle(Path(__file__).parent / "oracle" / "devkit_sweeps_check.py",
                        {"dataroot": str(subsampled / "sub2"), "version": VERSION,
                         "sample": sweep["sample_token"], "nsweeps": 2})
    points = np.array(answer["points"])
    lag = 1e-6 * (following["timestamp"] - sweep["timestamp"])
    assert set(np.round(points[:, 3], 6)) == {0.0, round(lag, 6)}
    assert convertkit(["infos", str(subsampled / "sub2"), "--format", "mmdet3d", "--out",
                       str(subsampled / "infos")]) == 0
    infos = PlainDataUnpickler(io.BytesIO((subsampled / "infos" / f"{VERSION}_infos_kitti360_train.pkl")
                                          .read_bytes())).load()
    info = next(i for i in infos["data_list"] if i["token"] == sweep["sample_token"])
    assert [s["sample_data_token"] for s in info["lidar_sweeps"]][0] == sweep["token"]
    key_from_sweep = np.linalg.inv(np.array(info["lidar_sweeps"][0]["lidar_points"]["lidar2sensor"]))
    raw = np.fromfile(subsampled / "sub2" / sweep["filename"], dtype=np.float32).reshape(-1, 5)[:, :3]
    raw = raw[~((np.abs(raw[:, 0]) < 1.0) & (np.abs(raw[:, 1]) < 1.0))]  # the devkit drops points within 1 m
    moved = raw.astype(np.float64) @ key_from_sweep[:3, :3].T + key_from_sweep[:3, 3]
    np.testing.assert_allclose(points[np.isclose(points[:, 3], lag, atol=1e-6), :3], moved, atol=2e-3)
