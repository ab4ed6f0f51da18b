"""A program that converts in-process (a notebook) and fixes a bad source file between two runs: the second run
reads the fixed file, not what the first run kept of it."""
from __future__ import annotations

import shutil

from test_converters_reliability import store_snapshot

from converters.cli import main as convertkit


def test_kitti360_box_xml_fixed_between_runs(kitti360_replica, kitti360_store, tmp_path, capsys):
    root = tmp_path / "source"
    shutil.copytree(kitti360_replica, root)
    xml = root / "data_3d_bboxes" / "train" / "2013_05_28_drive_0000_sync.xml"
    good = xml.read_bytes()
    xml.write_bytes(good[:3000])
    assert convertkit(["kitti360", str(root), str(tmp_path / "first"), "--quiet"]) == 2
    assert str(xml) in capsys.readouterr().err
    xml.write_bytes(good)
    assert convertkit(["kitti360", str(root), str(tmp_path / "second"), "--quiet"]) == 0
    assert store_snapshot(tmp_path / "second") == store_snapshot(kitti360_store)


def test_kitti360_poses_fixed_between_runs(kitti360_replica, kitti360_store, tmp_path, capsys):
    root = tmp_path / "source"
    shutil.copytree(kitti360_replica, root)
    poses = root / "data_poses" / "2013_05_28_drive_0000_sync" / "poses.txt"
    good = poses.read_text()
    poses.write_text(good + "12 1 2 3\n")
    assert convertkit(["kitti360", str(root), str(tmp_path / "first"), "--quiet"]) == 2
    assert str(poses) in capsys.readouterr().err
    poses.write_text(good)
    assert convertkit(["kitti360", str(root), str(tmp_path / "second"), "--quiet"]) == 0
    assert store_snapshot(tmp_path / "second") == store_snapshot(kitti360_store)


def test_fisheye3dod_metadata_fixed_between_runs(fisheye3dod_replica, tmp_path, capsys):
    root = tmp_path / "source"
    shutil.copytree(fisheye3dod_replica, root)
    assert convertkit(["fisheye3dod", str(root), str(tmp_path / "reference"), "--quiet"]) == 0
    metadata = sorted(root.glob("*/*/lidar/sensor_metadata.txt"))[0]
    good = metadata.read_text()
    metadata.write_text("garbage\n")
    assert convertkit(["fisheye3dod", str(root), str(tmp_path / "first"), "--quiet"]) == 2
    assert str(metadata) in capsys.readouterr().err
    metadata.write_text(good)
    assert convertkit(["fisheye3dod", str(root), str(tmp_path / "second"), "--quiet"]) == 0
    assert store_snapshot(tmp_path / "second") == store_snapshot(tmp_path / "reference")
