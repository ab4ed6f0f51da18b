"""``convertkit check``: a converted store is valid; each kind of damage is found and named."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from converters.cli import main as convertkit

VERSION = "v1.0-kitti360"


def edit(store: Path, table: str, change) -> None:
    path = store / VERSION / f"{table}.json"
    rows = json.loads(path.read_text())
    change(rows)
    path.write_text(json.dumps(rows))


def first(predicate):
    def change(rows):
        predicate(rows[0] if not isinstance(rows, dict) else rows)
    return change


DAMAGE = {
    "lidar file missing": (lambda s: next((s / "samples" / "LIDAR_TOP").iterdir()).unlink(), "missing"),
    "lidar file truncated": (lambda s: (lambda p: p.write_bytes(p.read_bytes()[:-4]))(
        next((s / "samples" / "LIDAR_TOP").iterdir())), "not a 5-float .pcd.bin"),
    "map png missing": (lambda s: next((s / "maps").iterdir()).unlink(), "field 'filename'"),
    "dangling instance": (lambda s: edit(s, "sample_annotation", first(lambda r: r.update(instance_token="x"))),
                          "field 'instance_token'"),
    "broken sample chain": (lambda s: edit(s, "sample", first(lambda r: r.update(next=""))), "field 'prev/next'"),
    "image size": (lambda s: edit(s, "sample_data", lambda rows: [r.update(width=r["width"] + 1) for r in rows
                                                                   if r["fileformat"] == "png"]),
                   "field 'width/height'"),
    "non-unit quaternion": (lambda s: edit(s, "ego_pose", first(lambda r: r.update(rotation=[1, 1, 0, 0]))),
                            "unit quaternion"),
    "ego z down": (lambda s: edit(s, "ego_pose", first(lambda r: r.update(rotation=[0.0, 1.0, 0.0, 0.0]))),
                   "not up"),
    "bad camera model": (lambda s: edit(s, "calibrated_sensor", lambda rows: [r.update(camera_model={"type": "x"})
                                                                              for r in rows if "camera_model" in r]),
                         "field 'camera_model'"),
    "zero box size": (lambda s: edit(s, "sample_annotation", first(lambda r: r.update(size=[0, 1, 1]))),
                      "field 'size'"),
    "predefined split": (lambda s: (s / VERSION / "splits.json").write_text(json.dumps({"val": []})),
                         "predefined"),
}


def test_converted_store_is_valid(kitti360_store, capsys):
    assert convertkit(["check", str(kitti360_store)]) == 0
    out = capsys.readouterr().out
    assert "2 scenes, 4 samples, 12 sample_data" in out and "cameras: CAM_LEFT, CAM_RIGHT" in out
    assert "store is valid" in out


@pytest.mark.parametrize("case", DAMAGE, ids=list(DAMAGE))
def test_damage_is_reported(case, kitti360_store, tmp_path, capsys):
    store = tmp_path / "store"
    shutil.copytree(kitti360_store, store, symlinks=True)
    damage, words = DAMAGE[case]
    damage(store)
    assert convertkit(["check", str(store)]) == 1
    problems = capsys.readouterr().err.strip().splitlines()
    assert problems and any(words in line and str(store) in line for line in problems), problems


def test_missing_table_is_a_usage_error(kitti360_store, tmp_path, capsys):
    store = tmp_path / "store"
    shutil.copytree(kitti360_store, store, symlinks=True)
    (store / VERSION / "instance.json").unlink()
    assert convertkit(["check", str(store)]) == 2
    assert "instance.json: missing table" in capsys.readouterr().err
