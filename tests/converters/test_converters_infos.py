"""``convertkit infos --format mmdet3d|mmdet3d-v0``: LiDAR-frame boxes equal the simulator's ground truth, paths
resolve with MMDetection3D's ``data_prefix``, sweeps carry the poses of the scans before, camera instances project
as OpenCV's omnidir model projects, and the 0.x layout holds the same content."""
from __future__ import annotations

import errno
import io
import json
import os
import shutil
from pathlib import Path, PurePosixPath

import numpy as np
import cv2
import pytest

from converters.cli import main as convertkit
from converters_store import PlainDataUnpickler

VERSION = "v1.0-fisheye3dod"


def mmdet3d_lidar_box(bbox_3d):
    """``(bottom-centre box, gravity_center box)`` as MMDetection3D 1.x builds them from an info's ``bbox_3d``.

    Written from its documentation: ``NuScenesDataset`` makes ``LiDARInstance3DBoxes(gt_bboxes_3d, box_dim=...,
    origin=(0.5, 0.5, 0.5))``; the box class keeps the bottom centre (its origin (0.5, 0.5, 0)), so the constructor
    shifts the position by ``dims * (dst_origin - src_origin)``, and ``gravity_center`` adds ``h / 2`` back.
    """
    box = np.array(bbox_3d, dtype=np.float64)
    bottom = box.copy()
    bottom[:3] += box[3:6] * (np.array([0.5, 0.5, 0.0]) - np.array([0.5, 0.5, 0.5]))
    gravity = bottom.copy()
    gravity[2] += bottom[5] / 2
    return bottom, gravity


def test_mmdet3d_infos_hold_the_ground_truth_boxes(fisheye3dod_replica, fisheye3dod_store, tmp_path):
    assert convertkit(["infos", str(fisheye3dod_store), "--format", "mmdet3d", "--out", str(tmp_path)]) == 0
    truth = json.loads((fisheye3dod_replica / "synthetic_ground_truth.json").read_text())
    frames = {f["frame_id"]: f for f in truth["frames"]}
    seen = 0
    for split in ("fisheye3dod_train", "fisheye3dod_val"):
        document = PlainDataUnpickler(io.BytesIO((tmp_path / f"{VERSION}_infos_{split}.pkl").read_bytes())).load()
        categories = document["metainfo"]["categories"]
        classes = sorted(categories, key=categories.get)
        assert list(categories.values()) == list(range(len(categories)))
        assert document["metainfo"]["dataset"] == "fisheye3dod" and document["metainfo"]["split"] == split
        for info in document["data_list"]:
            assert (fisheye3dod_store / "samples" / "LIDAR_TOP" / info["lidar_points"]["lidar_path"]).is_file()
            for channel, image in info["images"].items():
                assert (fisheye3dod_store / "samples" / channel / image["img_path"]).is_file()
                assert "lidar2img" not in image  # fisheye cameras: no 3x4 projection exists
            assert sorted(info["images"]) == ["CAM_BACK", "CAM_FRONT", "CAM_LEFT", "CAM_RIGHT"]
            frame = frames[info["lidar_points"]["lidar_path"].rsplit("__", 1)[1].split(".")[0]]
            assert len(info["instances"]) == len(frame["boxes"])
            rebuilt = [mmdet3d_lidar_box(i["bbox_3d"]) for i in info["instances"]]
            for box in frame["boxes"]:
                x, y, z, length, width, height, yaw = box["bounding_box"]  # the simulator's gravity centre
                match = [i for i, (bottom, gravity) in zip(info["instances"], rebuilt)
                         if np.abs(np.subtract(gravity, [x, y, z, length, width, height, yaw])).max() < 1e-6
                         and abs(bottom[2] - (z - height / 2)) < 1e-6]
                assert len(match) == 1
                assert classes[match[0]["bbox_label_3d"]] == box["class"] == classes[match[0]["bbox_label"]]
                assert match[0]["num_radar_pts"] == 0
                assert match[0]["num_lidar_pts"] == box["num_lidar_pts"]
                seen += 1
    assert seen > 20


def test_a_store_that_check_rejects_gets_one_line_and_no_infos(fisheye3dod_store, tmp_path, capsys):
    store = tmp_path / "store"
    shutil.copytree(fisheye3dod_store, store, symlinks=True)
    path = store / VERSION / "instance.json"
    instances = json.loads(path.read_text())
    instances[0]["category_token"] = "no-such-category"
    path.write_text(json.dumps(instances))
    assert convertkit(["infos", str(store), "--format", "mmdet3d", "--out", str(tmp_path / "infos")]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and str(path) in message and "field 'category_token'" in message
    assert not (tmp_path / "infos").exists()


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC], ids=["read-only", "full disk"])
def test_unwritable_out_is_one_line_naming_the_file(code, fisheye3dod_store, tmp_path, capsys, broken_disk):
    broken_disk(tmp_path / "infos", code)
    assert convertkit(["infos", str(fisheye3dod_store), "--format", "mmdet3d", "--out", str(tmp_path / "infos")]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and str(tmp_path / "infos" / f"{VERSION}_infos_") in message
    assert os.strerror(code) in message


KITTI360 = "v1.0-kitti360"


def load_infos(path):
    return PlainDataUnpickler(io.BytesIO(path.read_bytes())).load()


@pytest.fixture(scope="module")
def kitti360_infos(kitti360_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("infos")
    assert convertkit(["infos", str(kitti360_store), "--format", "mmdet3d", "--out", str(out / "v1")]) == 0
    assert convertkit(["infos", str(kitti360_store), "--format", "mmdet3d-v0", "--out", str(out / "v0")]) == 0
    return {layout: {split: load_infos(out / layout / f"{KITTI360}_infos_{split}.pkl")
                     for split in ("kitti360_train", "kitti360_val")} for layout in ("v1", "v0")}


def test_sweeps_move_static_boxes_onto_their_place_in_the_key_frame(kitti360_infos):
    """A static box of the previous sample, moved by the sweep's transform, lands on the same box of this sample."""
    checked = 0
    for document in kitti360_infos["v1"].values():
        previous, current = document["data_list"]
        assert previous["lidar_sweeps"] == []
        (sweep,) = current["lidar_sweeps"]
        assert PurePosixPath(sweep["lidar_points"]["lidar_path"]).name == previous["lidar_points"]["lidar_path"]
        assert sweep["lidar_points"]["lidar_path"].startswith("samples/LIDAR_TOP/")  # mmdet3d's pts prefix rule
        sweep_to_key = np.linalg.inv(np.array(sweep["lidar_points"]["lidar2sensor"]))
        before = {i["instance_token"]: i for i in previous["instances"]}
        for instance in current["instances"]:
            old = before.get(instance["instance_token"])
            if old is None or not np.allclose(instance["velocity"], 0.0):
                continue
            moved = sweep_to_key[:3, :3] @ old["bbox_3d"][:3] + sweep_to_key[:3, 3]
            np.testing.assert_allclose(moved, instance["bbox_3d"][:3], atol=1e-6)
            checked += 1
    assert checked >= 5


def omnidir_project(camera_model, points):
    """Pixels of camera-frame points through OpenCV's omnidir (MEI) model, in the stored (cropped) image."""
    p = camera_model["parameters"]
    K = np.array([[p["gamma1"], p["skew"], p["u0"]], [0.0, p["gamma2"], p["v0"]], [0.0, 0.0, 1.0]])
    tangential = (p["p1"], p["p2"]) if p["tangential"] else (0.0, 0.0)
    D = np.array([[p["k1"], p["k2"], *tangential]])
    uv, _ = cv2.omnidir.projectPoints(np.asarray(points, dtype=np.float64).reshape(-1, 1, 3), np.zeros(3),
                                      np.zeros(3), K, p["xi"], D)
    window = camera_model.get("image_crop", {}).get("window", (0, 0))
    return uv.reshape(-1, 2) - np.array(window[:2], dtype=np.float64)


def camera_box_corners(bbox_3d):
    """Corners of an MMDetection3D camera box ``[x, y, z, l, h, w, yaw]`` (gravity centre; yaw about y; its x_size
    along (cos yaw, 0, -sin yaw)), written from MMDetection3D's documented convention."""
    x, y, z, length, height, width, yaw = bbox_3d
    c, s = np.cos(yaw), np.sin(yaw)
    axes = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # rows: length, height, width directions
    signs = np.array([[a, b, d] for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)], dtype=np.float64)
    return np.array([x, y, z]) + (0.5 * signs * [length, height, width]) @ axes


def lidar_box_corners(bbox_3d):
    x, y, z, length, width, height, yaw = bbox_3d
    c, s = np.cos(yaw), np.sin(yaw)
    axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    signs = np.array([[a, b, d] for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)], dtype=np.float64)
    return np.array([x, y, z]) + (0.5 * signs * [length, width, height]) @ axes


def test_camera_instances_project_as_opencv_omnidir_and_hold_the_camera_frame_box(kitti360_infos):
    checked = 0
    for document in kitti360_infos["v1"].values():
        for info in document["data_list"]:
            by_token = {i["sample_annotation_token"]: i for i in info["instances"]}
            for channel, instances in info["cam_instances"].items():
                image = info["images"][channel]
                lidar2cam = np.array(image["lidar2cam"])
                for instance in instances:
                    centre = np.array(instance["bbox_3d"][:3])
                    np.testing.assert_allclose(instance["center_2d"], omnidir_project(image["camera_model"],
                                                                                      centre)[0], atol=1e-6)
                    assert instance["depth"] == pytest.approx(centre[2])
                    x1, y1, x2, y2 = instance["bbox"]
                    assert 0 <= x1 < x2 <= image["width"] and 0 <= y1 < y2 <= image["height"]
                    matches = [lidar for lidar in info["instances"] if lidar["bbox_label"] == instance["bbox_label"]
                               and np.allclose(lidar2cam[:3, :3] @ lidar["bbox_3d"][:3] + lidar2cam[:3, 3], centre)]
                    assert len(matches) == 1
                    corners = lidar_box_corners(matches[0]["bbox_3d"]) @ lidar2cam[:3, :3].T + lidar2cam[:3, 3]
                    # a camera box is upright about the camera's y axis: exact up to the camera's tilt from the
                    # LiDAR's vertical, which moves a corner by at most the tilt times the box's half diagonal
                    tilt = np.arccos(-lidar2cam[1, :3] @ [0.0, 0.0, 1.0])
                    half_diagonal = 0.5 * np.linalg.norm(matches[0]["bbox_3d"][3:6])
                    distances = np.linalg.norm(camera_box_corners(instance["bbox_3d"])[:, None] - corners[None], axis=2)
                    assert distances.min(axis=1).max() <= 2 * np.sin(tilt) * half_diagonal + 1e-6
                    assert 0 < tilt < np.radians(10)
                    # the corners that omnidir puts inside the image lie inside the 2-D box
                    uv = omnidir_project(image["camera_model"], corners)
                    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= image["width"]) & (uv[:, 1] >= 0) \
                        & (uv[:, 1] <= image["height"]) & (corners[:, 2] > -0.4 * np.linalg.norm(corners, axis=1))
                    assert np.all((uv[inside] >= [x1 - 1e-6, y1 - 1e-6]) & (uv[inside] <= [x2 + 1e-6, y2 + 1e-6]))
                    checked += 1
            assert set(by_token)
    assert checked >= 5


def test_the_0x_layout_holds_the_same_boxes_and_sweeps_as_the_1x_layout(kitti360_infos, kitti360_store):
    for split, document in kitti360_infos["v1"].items():
        legacy = kitti360_infos["v0"][split]
        assert legacy["metadata"]["version"] == KITTI360
        for info, old in zip(document["data_list"], legacy["infos"], strict=True):
            assert old["token"] == info["token"] and Path(old["lidar_path"]).is_file()
            assert old["lidar_path"] == f"{kitti360_store}/samples/LIDAR_TOP/{info['lidar_points']['lidar_path']}"
            np.testing.assert_allclose(old["gt_boxes"], [i["bbox_3d"] for i in info["instances"]])
            np.testing.assert_allclose(old["gt_velocity"], [i["velocity"] for i in info["instances"]])
            assert [info["instances"][k]["bbox_label"] for k in range(len(old["gt_names"]))] == \
                [document["metainfo"]["categories"][n] for n in old["gt_names"]]
            assert sorted(old["cams"]) == sorted(info["images"])
            for new_sweep, old_sweep in zip(info["lidar_sweeps"], old["sweeps"], strict=True):
                # the 0.x transform (points @ R.T + T) is the inverse of the 1.x lidar2sensor
                transform = np.eye(4)
                transform[:3, :3], transform[:3, 3] = old_sweep["sensor2lidar_rotation"], \
                    old_sweep["sensor2lidar_translation"]
                np.testing.assert_allclose(transform @ np.array(new_sweep["lidar_points"]["lidar2sensor"]), np.eye(4),
                                           atol=1e-9)
            for channel, cam in old["cams"].items():
                assert Path(cam["data_path"]).is_file() and cam["type"] == "camera"
                lidar2cam = np.array(info["images"][channel]["lidar2cam"])
                np.testing.assert_allclose(lidar2cam[:3, :3] @ cam["sensor2lidar_rotation"], np.eye(3), atol=1e-9)


def test_negative_sweeps_is_one_line(kitti360_store, tmp_path, capsys):
    assert convertkit(["infos", str(kitti360_store), "--format", "mmdet3d", "--sweeps", "-1",
                       "--out", str(tmp_path)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "--sweeps" in message
