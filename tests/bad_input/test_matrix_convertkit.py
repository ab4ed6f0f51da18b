"""``convertkit`` over the bad-input classes: conversions (``kitti360`` here; the other datasets and most source
classes in tests/converters/test_converters_bad_input.py), ``check``, ``infos``, ``render`` and ``merge``.

Every row: exit 2 (``check``: 1 for a store it can read but that breaks a rule, one line per problem; 2 for one it
cannot read), one line naming the file and field, no traceback, and no output written or the earlier one untouched.

Where each class of a conversion is covered (test_converters_bad_input.CASES / OTHER_CASES unless named here):
missing (scan, image), empty (scan; here: timestamps, XML, calibration), truncated (scan, image, XML), non-finite
(here: scan, XML transform, calibration, YAML), wrong type (numeric strings in a label box; here: XML semanticId),
wrong count (timestamps, pose line), duplicate (XML object, label, ImageSets frame, split index), dangling reference
(image without a pose), encoding (non-UTF-8 calibration; here: split list), path escape (symlinks leaving the root),
unwritable output and full disk (test_converters_reliability.test_unwritable_output_is_one_line_naming_it),
interrupted write (test_converters_reliability: SIGKILL and a crashed run resume to identical stores).
Not applicable: ``check`` writes nothing (no unwritable output, full disk or interrupted write); ``render`` and
``infos`` read only checked stores, so their store classes are those of ``check``.
"""
from __future__ import annotations

import errno
import json
import os
import re
import shutil
from pathlib import Path

import pytest
from matrix import SPLIT_DAMAGE, STORE_DAMAGE, VERSION, copy_store, one_error_line, tree_digest

from converters.cli import main as convertkit

SEQUENCE = "2013_05_28_drive_0000_sync"
SCAN = f"data_3d_raw/{SEQUENCE}/velodyne_points/data/0000000001.bin"
XML = f"data_3d_bboxes/train/{SEQUENCE}.xml"
NAN_FLOAT32 = b"\x00\x00\xc0\x7f"
UNREADABLE = {"missing table", "empty table", "truncated table", "table not a list", "duplicate key",
              "non-UTF-8 table", "nested too deeply", "byte-order mark"}


def edit(relative: str, change):
    def damage(root: Path) -> Path:
        path = root / relative
        path.write_bytes(change(path.read_bytes()))
        return path
    return damage


# class -> (damage of the replica returning the file it damaged, words): extends test_converters_bad_input.
SOURCE_DAMAGE = {
    "non-finite scan": (edit(SCAN, lambda d: NAN_FLOAT32 * 4 + d[16:]), "scan holds non-finite values"),
    "non-finite XML transform": (edit(XML, lambda d: re.sub(rb"(<transform.*?<data>)\s*\S+", rb"\1 nan", d, count=1,
                                                            flags=re.S)), "transform: expected 16 finite numbers"),
    "infinite calibration": (edit("calibration/calib_cam_to_velo.txt", lambda d: b"inf " + d.split(b" ", 1)[1]),
                             "expected 12 finite numbers"),
    "non-finite YAML": (edit("calibration/image_02.yaml", lambda d: re.sub(rb"xi: \S+", b"xi: .nan", d)),
                        "xi: expected a finite number"),
    "repeated YAML key": (edit("calibration/image_02.yaml", lambda d: d + b"\nimage_width: 5\n"),
                          "found key 'image_width' twice"),
    "XML field of wrong type": (edit(XML, lambda d: re.sub(rb"<semanticId>\d+</semanticId>",
                                                           b"<semanticId>car</semanticId>", d, count=1)),
                                "must be integers"),
    "empty timestamps": (edit(f"data_3d_raw/{SEQUENCE}/velodyne_points/timestamps.txt", lambda d: b""),
                         "mismatched timestamp count"),
    "empty XML": (edit(XML, lambda d: b""), "corrupt XML"),
    "empty calibration": (edit("calibration/image_02.yaml", lambda d: b""), "empty"),
    "non-UTF-8 split list": (edit("data_3d_semantics/train/2013_05_28_drive_val.txt", lambda d: b"\xff\xfe" + d),
                             "utf-8"),
    "XML timestamp beyond the sequence": (edit(XML, lambda d: re.sub(rb"<timestamp>\d+</timestamp>",
                                                                      b"<timestamp>99999</timestamp>", d, count=1)),
                                          "field 'timestamp' 99999 names no frame"),
    "window without frames": (edit("data_3d_semantics/train/2013_05_28_drive_val.txt",
                                   lambda d: re.sub(rb"/static/\d+_\d+\.ply", b"/static/0000090000_0000090005.ply", d)),
                              "has no frame with a pose"),
    "window listed twice": (edit("data_3d_semantics/train/2013_05_28_drive_val.txt",
                                 lambda d: d.rstrip(b"\n") + b"\n" + d.strip().splitlines()[0] + b"\n"),
                            "is listed twice"),
}


@pytest.fixture
def replica(tiny_replica, tmp_path) -> Path:
    root = tmp_path / "source"
    shutil.copytree(tiny_replica, root)
    return root


@pytest.mark.parametrize("case", SOURCE_DAMAGE, ids=list(SOURCE_DAMAGE))
def test_bad_source(case, replica, tmp_path, capsys):
    damage, words = SOURCE_DAMAGE[case]
    path = damage(replica)
    out = tmp_path / "store"
    assert convertkit(["kitti360", str(replica), str(out), "--quiet"]) == 2
    one_error_line(capsys, "convertkit", str(path), words)
    assert not (out / VERSION).exists()


@pytest.mark.parametrize("option, words", [(["--workers", "0"], "--workers"), (["--subsample", "0"], "--subsample"),
                                           (["--shard", "3/2"], "--shard"), (["--images", "paint"], "--images")])
def test_bad_conversion_option(option, words, tiny_replica, tmp_path, capsys):
    out = tmp_path / "store"
    assert convertkit(["kitti360", str(tiny_replica), str(out), "--quiet", *option]) == 2
    one_error_line(capsys, "convertkit", words)
    assert not out.exists()


def test_conversion_into_a_file(tiny_replica, tmp_path, capsys):
    out = tmp_path / "store"
    out.write_text("a file")
    assert convertkit(["kitti360", str(tiny_replica), str(out), "--quiet"]) == 2
    one_error_line(capsys, "convertkit", str(out))
    assert out.read_text() == "a file"


@pytest.fixture
def store(tiny_store, tmp_path) -> Path:
    return copy_store(tiny_store, tmp_path / "store")


@pytest.mark.parametrize("case", STORE_DAMAGE, ids=list(STORE_DAMAGE))
def test_check_of_a_damaged_store(case, store, capsys):
    damage, words = STORE_DAMAGE[case]
    path = damage(store / VERSION)
    unreadable = case in UNREADABLE
    assert convertkit(["check", str(store)]) == (2 if unreadable else 1)
    one_error_line(capsys, "convertkit", str(path), words, prefix=unreadable)


@pytest.mark.parametrize("case", SPLIT_DAMAGE, ids=list(SPLIT_DAMAGE))
def test_check_of_damaged_splits(case, store, capsys):
    damage, words = SPLIT_DAMAGE[case]
    path = damage(store / VERSION)
    assert convertkit(["check", str(store)]) == 1
    one_error_line(capsys, "convertkit", str(path), words, prefix=False)


def first_sensor_file(store: Path, channel: str) -> Path:
    """The first file of a channel, as a plain file (a linked image is copied in place of its link)."""
    path = sorted((store / "samples" / channel).iterdir())[0]
    data = path.read_bytes()
    path.unlink()
    path.write_bytes(data)
    return path


SENSOR_DAMAGE = {
    "missing scan": ("LIDAR_TOP", lambda p: p.unlink(), "missing"),
    "empty scan": ("LIDAR_TOP", lambda p: p.write_bytes(b""), "empty scan"),
    "truncated scan": ("LIDAR_TOP", lambda p: p.write_bytes(p.read_bytes()[:-8]), "not a 5-float .pcd.bin"),
    "non-finite scan": ("LIDAR_TOP", lambda p: p.write_bytes(NAN_FLOAT32 * 5 + p.read_bytes()[20:]),
                        "scan holds non-finite values"),
    "truncated image": ("CAM_LEFT", lambda p: p.write_bytes(p.read_bytes()[:-100]), "truncated image"),
    "empty image": ("CAM_LEFT", lambda p: p.write_bytes(b""), "field 'width/height'"),
}


@pytest.mark.parametrize("case", SENSOR_DAMAGE, ids=list(SENSOR_DAMAGE))
def test_check_of_damaged_sensor_files(case, store, capsys):
    channel, damage, words = SENSOR_DAMAGE[case]
    path = first_sensor_file(store, channel)
    damage(path)
    assert convertkit(["check", str(store)]) == 1
    one_error_line(capsys, "convertkit", str(path), words, prefix=False)


@pytest.mark.parametrize("field, value, words", [
    ("camera_intrinsic", [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]], "3x3 matrix of finite numbers"),
    ("camera_intrinsic", [["1", 0, 0], [0, 1, 0], [0, 0, 1]], "3x3 matrix of finite numbers"),
    ("camera_intrinsic", [[1, 0], [0]], "3x3 matrix of finite numbers"),
], ids=["non-finite", "numeric string", "ragged"])
def test_check_of_a_bad_camera_intrinsic(field, value, words, store, capsys):
    path = store / VERSION / "calibrated_sensor.json"
    rows = json.loads(path.read_text())
    next(r for r in rows if r["camera_intrinsic"]).update({field: value})
    path.write_text(json.dumps(rows))
    assert convertkit(["check", str(store)]) == 1
    one_error_line(capsys, "convertkit", str(path), f"field '{field}'", words, prefix=False)


@pytest.mark.parametrize("case", ["missing table", "nested too deeply", "duplicate key", "non-finite translation",
                                  "dangling reference", "filename leaving the store"])
def test_infos_of_a_damaged_store_writes_nothing(case, store, tmp_path, capsys):
    damage, words = STORE_DAMAGE[case]
    path = damage(store / VERSION)
    out = tmp_path / "infos"
    assert convertkit(["infos", str(store), "--format", "mmdet3d", "--out", str(out)]) == 2
    one_error_line(capsys, "convertkit", str(path), words)
    assert not out.exists()


@pytest.fixture
def earlier_infos(tiny_store, tmp_path) -> tuple[Path, dict]:
    out = tmp_path / "infos"
    assert convertkit(["infos", str(tiny_store), "--format", "mmdet3d", "--out", str(out)]) == 0
    return out, tree_digest(out)


def infos(store: Path, out: Path) -> int:
    return convertkit(["infos", str(store), "--format", "mmdet3d", "--out", str(out)])


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC], ids=["read-only", "full disk"])
def test_infos_to_an_unwritable_folder_leaves_the_earlier_files(code, earlier_infos, tiny_store, capsys,
                                                               broken_disk):
    out, before = earlier_infos
    capsys.readouterr()
    broken_disk(out, code)
    assert infos(tiny_store, out) == 2
    one_error_line(capsys, "convertkit", str(out), f"cannot write ({os.strerror(code)})")
    assert tree_digest(out) == before and not list(out.glob(".*"))


def test_infos_into_a_file(tiny_store, tmp_path, capsys):
    out = tmp_path / "infos"
    out.write_text("a file")
    assert infos(tiny_store, out) == 2
    one_error_line(capsys, "convertkit", str(out), "cannot write")
    assert out.read_text() == "a file"


def test_interrupted_infos_leave_the_earlier_files(earlier_infos, tiny_store, capsys, monkeypatch):
    out, before = earlier_infos

    def interrupted(*_args):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "replace", interrupted)
    assert infos(tiny_store, out) == 130
    assert capsys.readouterr().err.strip().endswith("convertkit: interrupted")
    assert tree_digest(out) == before and not list(out.glob(".*"))


def sample_token(store: Path) -> str:
    return json.loads((store / VERSION / "sample.json").read_text())[0]["token"]


@pytest.mark.parametrize("case", ["unknown sample", "not a PNG name", "read-only"])
def test_render_refusals(case, tiny_store, tmp_path, capsys, broken_disk):
    token, out = sample_token(tiny_store), tmp_path / "view.png"
    words = ["cannot write"]
    if case == "unknown sample":
        token, words = "nope", ["--sample", "'nope'"]
    elif case == "not a PNG name":
        out, words = tmp_path / "view.txt", ["--out", "expected a .png file"]
    else:
        broken_disk(tmp_path, errno.EROFS)
    assert convertkit(["render", str(tiny_store), "--sample", token, "--out", str(out)]) == 2
    one_error_line(capsys, "convertkit", *words)
    assert not out.is_file()


@pytest.mark.parametrize("case", ["missing shard", "not a conversion", "shard listed twice", "output not empty"])
def test_merge_refusals(case, tiny_replica, tiny_store, tmp_path, capsys):
    shards, out, words = [tiny_store], tmp_path / "merged", ""
    if case == "missing shard":
        shards, words = [tmp_path / "absent"], "shard folder not found"
    elif case == "not a conversion":
        shards, words = [tiny_replica], "not a convertkit output folder"
    elif case == "shard listed twice":
        shards, words = [tiny_store, tiny_store], "listed twice"
    else:
        out.mkdir()
        (out / "keep.txt").write_text("mine")
        words = "not an empty folder"
    assert convertkit(["merge", *map(str, shards), str(out)]) == 2
    one_error_line(capsys, "convertkit", words)
    assert (out / "keep.txt").read_text() == "mine" if case == "output not empty" else not out.exists()
