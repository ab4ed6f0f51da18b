"""KITTI-360 replica extras: SICK push-broom scans and the data_3d_semantics windows, read with the official devkit
and open3d and checked against the simulated world's geometry."""
from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest
from calibkit.io.kitti360_calib import read_transforms

from converters.synth.kitti360 import SEQUENCE, Kitti360Writer
from converters.synth.sick import SCANS_PER_FRAME
from tests.synth.conftest import KITTI360_FRAMES, KITTI360_SCALE, KITTI360_SEED, quiet


@pytest.fixture(scope="module")
def world():
    return Kitti360Writer(KITTI360_SEED, KITTI360_FRAMES, KITTI360_SCALE).world


@pytest.fixture(scope="module")
def offset(kitti360_replica):
    return np.array(json.loads((kitti360_replica / "synthetic_ground_truth.json").read_text())["world_offset"])


def _surface_distance(world, points_local):
    """Distance ``(N,)`` of local-world points to the nearest building/wall box surface."""
    best = np.full(len(points_local), np.inf)
    for structure in world.structures:
        c, s = np.cos(structure.yaw), np.sin(structure.yaw)
        offset = points_local - structure.centre
        local = np.stack([c * offset[:, 0] + s * offset[:, 1], -s * offset[:, 0] + c * offset[:, 1], offset[:, 2]], 1)
        excess = np.abs(local) - np.asarray(structure.size) / 2
        outside = np.linalg.norm(np.maximum(excess, 0), axis=1)
        best = np.minimum(best, np.where(np.all(excess <= 0, 1), -excess.max(1), outside))
    return best


def _rigid(path, key=""):
    return read_transforms(path)[key]


def test_sick_scans_lie_on_the_buildings(kitti360scripts, kitti360_replica, monkeypatch, world, offset):
    monkeypatch.setenv("KITTI360_DATASET", str(kitti360_replica))
    viewer = kitti360scripts.viewer.Kitti360Viewer3DRaw(seq=0, mode="sick")
    stamps = (kitti360_replica / "data_3d_raw" / SEQUENCE / "sick_points" / "timestamps.txt").read_text().splitlines()
    assert len(stamps) == SCANS_PER_FRAME * KITTI360_FRAMES and stamps == sorted(stamps)
    calibration = kitti360_replica / "calibration"
    # Spec chain: T_pose<-velo = calib_cam_to_pose[image_00] . inv(calib_cam_to_velo); T_velo<-sick from the file.
    pose_from_velo = _rigid(calibration / "calib_cam_to_pose.txt", "image_00") @ np.linalg.inv(
        _rigid(calibration / "calib_cam_to_velo.txt"))
    velo_from_sick = _rigid(calibration / "calib_sick_to_velo.txt")
    poses = np.loadtxt(kitti360_replica / "data_poses" / SEQUENCE / "poses.txt")
    distances = []
    for row in poses:
        frame = int(row[0])
        world_from_sick = np.vstack([row[1:].reshape(3, 4), [0, 0, 0, 1]]) @ pose_from_velo @ velo_from_sick
        for k in range(SCANS_PER_FRAME):
            points = viewer.loadSickData(frame * SCANS_PER_FRAME + k).astype(np.float64)
            assert points.shape[1] == 3 and np.all(points[:, 0] == 0) and np.all(points[:, 2] >= -1e-6)
            if k == 0:     # the frame's pose is the first scan's pose
                distances.append(_surface_distance(world, points @ world_from_sick[:3, :3].T
                                                   + world_from_sick[:3, 3] - offset))
    distances = np.concatenate(distances)
    assert len(distances) > 20
    assert np.mean(np.abs(distances) < 0.05) > 0.9      # the rest: poles, lamps, signs, vehicles


def test_semantic_windows_follow_the_devkit_and_the_world(kitti360scripts, kitti360_replica, world, offset):
    listed = []
    for split in ("train", "val"):
        listed += (kitti360_replica / "data_3d_semantics" / "train" / f"2013_05_28_drive_{split}.txt").read_text().split()
    reader = quiet(kitti360scripts.annotation.Annotation3DPly, str(kitti360_replica / "data_3d_semantics"), SEQUENCE)
    assert [str(kitti360_replica / path) for path in listed] == reader.pcdFileList
    labels = {label.id for label in kitti360scripts.labels.labels}
    for path in reader.pcdFileList:
        data = reader.readBinaryPly(path)
        cloud = o3d.t.io.read_point_cloud(path)
        np.testing.assert_array_equal(cloud.point.positions.numpy(), data[:, :3].astype(np.float32))
        semantic = data[:, 6].astype(int)
        assert len(data) > 1000 and set(semantic) <= labels and np.all(data[:, 8] == 1)
        np.testing.assert_array_equal(cloud.point.semantic.numpy()[:, 0], semantic)
        road = data[semantic == kitti360scripts.labels.name2label["road"].id, :3]
        assert len(road) > 100 and np.all(np.abs(road[:, 2] - offset[2]) < 0.1)
        building = data[semantic == kitti360scripts.labels.name2label["building"].id, :3]
        assert len(building) > 100
        assert np.mean(np.abs(_surface_distance(world, building - offset)) < 0.08) > 0.95
