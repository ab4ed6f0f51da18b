"""Sequence- and scene-level bad input: ``--skip-bad`` skips the whole sequence (or scene) and lists it in the
report while the rest of the store is exactly the store of the good part; without it the run stops naming the file."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from test_converters_reliability import snapshot, store_snapshot

import converters.kitti360
from converters.cli import main as convertkit

GOOD, BAD = "2013_05_28_drive_0000_sync", "2013_05_28_drive_0002_sync"
VERSION = "v1.0-kitti360"


def two_sequences(replica: Path, root: Path) -> Path:
    """The replica plus a copy of its sequence under another name, with its windows in the split lists."""
    shutil.copytree(replica, root)
    for folder in ("data_2d_raw", "data_3d_raw", "data_poses"):
        shutil.copytree(root / folder / GOOD, root / folder / BAD)
    boxes = root / "data_3d_bboxes" / "train"
    shutil.copy(boxes / f"{GOOD}.xml", boxes / f"{BAD}.xml")
    for lists in (root / "data_3d_semantics" / "train").glob("2013_05_28_drive_*.txt"):
        text = lists.read_text()
        lists.write_text(text + text.replace(GOOD, BAD))
    return root


def corrupt_poses(root: Path) -> Path:
    path = root / "data_poses" / BAD / "poses.txt"
    path.write_text(path.read_text() + "12 1 2 3\n")
    return path


def corrupt_xml(root: Path) -> Path:
    path = root / "data_3d_bboxes" / "train" / f"{BAD}.xml"
    path.write_text(path.read_text()[:3000])
    return path


@pytest.mark.parametrize("damage, workers", [(corrupt_poses, "1"), (corrupt_xml, "1"), (corrupt_xml, "2")],
                         ids=["poses", "xml", "xml-2-workers"])
def test_skip_bad_skips_the_sequence_and_keeps_the_rest_exact(damage, workers, kitti360_replica, kitti360_store,
                                                              tmp_path):
    """A corrupt XML is found while the sequences' boxes are read before conversion (in parallel with 2 workers)."""
    root = two_sequences(kitti360_replica, tmp_path / "source")
    path = damage(root)
    out = tmp_path / "store"
    assert convertkit(["kitti360", str(root), str(out), "--quiet", "--skip-bad", "--workers", workers]) == 0
    report = json.loads((out / "conversion_report.json").read_text())
    assert [(s["scene"], s["frame"]) for s in report["skipped"]] == \
        [("kitti360-0002-0000000000-0000000001", None), ("kitti360-0002-0000000002-0000000003", None)]
    assert all(str(path) in s["error"] for s in report["skipped"])
    # the good sequence converts exactly as it does alone (tables byte for byte, images by content)
    assert store_snapshot(out) == store_snapshot(kitti360_store)
    assert convertkit(["check", str(out)]) == 0


@pytest.mark.parametrize("damage, workers", [(corrupt_poses, "1"), (corrupt_xml, "2")], ids=["poses", "xml-2-workers"])
def test_bad_sequence_stops_without_skip_bad(damage, workers, kitti360_replica, tmp_path, capsys):
    """The stop comes before any frame is converted."""
    root = two_sequences(kitti360_replica, tmp_path / "source")
    path = damage(root)
    assert convertkit(["kitti360", str(root), str(tmp_path / "store"), "--quiet", "--workers", workers]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and str(path) in message
    assert not (tmp_path / "store" / VERSION).exists()
    assert not list((tmp_path / "store").glob("samples/*/*"))


def test_both_sequences_convert_when_good(kitti360_replica, tmp_path):
    """The two-sequence source itself is valid: both sequences' scenes are converted (the tests above are not
    vacuous), into the same store whether their boxes are read in one process or in two."""
    root = two_sequences(kitti360_replica, tmp_path / "source")
    for workers in ("1", "2"):
        assert convertkit(["kitti360", str(root), str(tmp_path / workers), "--quiet", "--workers", workers]) == 0
    scenes = json.loads((tmp_path / "1" / VERSION / "scene.json").read_text())
    assert sorted(s["name"][:13] for s in scenes) == ["kitti360-0000"] * 2 + ["kitti360-0002"] * 2
    assert snapshot(tmp_path / "1") == snapshot(tmp_path / "2")


@pytest.mark.parametrize("workers", ["1", "2"])
def test_fisheye3dod_bad_scene_metadata_skips_the_scene(workers, fisheye3dod_replica, tmp_path, capsys):
    """A corrupt sensor_metadata.txt makes its scene bad: listed with --skip-bad, a one-line stop without it."""
    root = tmp_path / "source"
    shutil.copytree(fisheye3dod_replica, root)
    path = sorted(root.glob("*/*/lidar/sensor_metadata.txt"))[0]
    path.write_text("garbage\n")
    assert convertkit(["fisheye3dod", str(root), str(tmp_path / "stop"), "--quiet", "--workers", workers]) == 2
    message = capsys.readouterr().err.strip()
    assert str(path) in message and len(message.splitlines()) == 1
    assert convertkit(["fisheye3dod", str(root), str(tmp_path / "skip"), "--quiet", "--skip-bad",
                       "--workers", workers]) == 0
    report = json.loads((tmp_path / "skip" / "conversion_report.json").read_text())
    assert report["skipped"] and all(s["frame"] is None and str(path) in s["error"] for s in report["skipped"])
    assert report["samples"] == 0


def test_dataset_level_bad_input_stops_even_with_skip_bad(kitti360_replica, tmp_path, capsys):
    root = tmp_path / "source"
    shutil.copytree(kitti360_replica, root)
    (root / "calibration" / "image_02.yaml").write_text("%YAML:1.0\nmodel_type: [MEI\n")
    assert convertkit(["kitti360", str(root), str(tmp_path / "store"), "--quiet", "--skip-bad"]) == 2
    assert str(root / "calibration" / "image_02.yaml") in capsys.readouterr().err
    assert not (tmp_path / "store" / ".fragments").exists()


def test_undecodable_image_is_a_bad_frame_when_cropping(kitti360_replica, tmp_path):
    root = tmp_path / "source"
    shutil.copytree(kitti360_replica, root)
    image = root / "data_2d_raw" / GOOD / "image_03" / "data_rgb" / "0000000001.png"
    image.write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    out = tmp_path / "store"
    assert convertkit(["kitti360", str(root), str(out), "--quiet", "--skip-bad", "--images", "crop", "220x80"]) == 0
    report = json.loads((out / "conversion_report.json").read_text())
    assert [(s["frame"], str(image) in s["error"]) for s in report["skipped"]] == [(1, True)]
    assert report["samples"] == 3


def die_reading(xml: Path, part):
    os._exit(1)


def test_a_dying_box_reader_ends_the_run_with_one_line(kitti360_replica, tmp_path, capsys, monkeypatch):
    """A process reading a sequence's XML in parallel that dies (e.g. killed for memory) stops before any frame."""
    root = two_sequences(kitti360_replica, tmp_path / "source")
    monkeypatch.setattr(converters.kitti360, "read_objects", die_reading)
    assert convertkit(["kitti360", str(root), str(tmp_path / "store"), "--quiet", "--workers", "2"]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "reading the box XMLs died" in message and "--workers" in message
    assert not list((tmp_path / "store").glob("samples/*/*"))
