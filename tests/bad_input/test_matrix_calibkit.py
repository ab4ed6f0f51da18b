"""``calibkit`` info / project / unproject / convert-model / synth-board over the bad-input classes: each row exits
2 with one line naming the file (or option) and what is wrong, no traceback, and leaves no output.

Classes that do not apply: *dangling reference* and *path escape* (a calibration file names no other file; the
commands read exactly the paths given). ``fit-ocam`` options and inputs are rows here, its real-photo refusals in
tests/calibkit/test_calibkit_fit_real.py; ``fit-extrinsics`` has its pairs file here and its other inputs in
tests/calibkit/test_calibkit_extrinsics_cli.py, ``fill-dur360bev`` in test_calibkit_fill_dur360bev.py. NaN in a points or pixels array
is not refused: the commands write NaN for rows that do not map (``project --help``), so a NaN row read back (an
``unproject`` result fed to ``project``) maps to NaN again.
"""
from __future__ import annotations

import errno
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from matrix import one_error_line

from calibkit.cli import main

YAML = Path(__file__).resolve().parents[1] / "data" / "kitti360" / "calibration" / "image_02.yaml"
EUCM = {"model": "eucm", "width": 64, "height": 48,
        "parameters": {"fx": 30.0, "fy": 30.0, "cx": 32.0, "cy": 24.0, "alpha": 0.5, "beta": 1.0}}


def npy(array) -> bytes:
    import io

    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=True)
    return buffer.getvalue()


GOOD_POINTS = npy(np.array([[0.1, 0.2, 1.0]]))

# class -> (file name, content, words): the calibration file given to ``calibkit info``.
CALIBRATIONS = {
    "missing": ("absent.yaml", None, "no such calibration file"),
    "empty": ("empty.yaml", b"", "the calibration file is empty"),
    "truncated": ("cut.yaml", YAML.read_bytes()[:400], "missing"),
    "non-finite": ("nan.yaml", YAML.read_bytes().replace(b"xi: 2.2134047507854890e+00", b"xi: .nan"),
                   "xi: expected a finite number"),
    "wrong type": ("type.json", json.dumps({**EUCM, "parameters": "fx=30"}).encode(), "parameters"),
    "wrong count": ("count.json", json.dumps({**EUCM, "parameters": {"fx": 30.0}}).encode(), "missing fy"),
    "duplicate YAML key": ("twice.yaml", YAML.read_bytes() + b"\nimage_width: 5\n", "found key 'image_width' twice"),
    "duplicate JSON key": ("twice.json", json.dumps(EUCM).replace('"model"', '"model": "kb", "model"').encode(),
                           "key 'model' appears twice"),
    "nested too deeply": ("deep.json", b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    "encoding": ("latin.yaml", YAML.read_bytes().replace(b"MEI", b"M\xc9I"), "utf-8"),
    "unknown format": ("camera.abc", b"model: eucm\n", "unrecognised calibration format"),
}


@pytest.mark.parametrize("case", CALIBRATIONS, ids=list(CALIBRATIONS))
def test_bad_calibration_file(case, tmp_path, capsys):
    name, content, words = CALIBRATIONS[case]
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    assert main(["info", str(path)]) == 2
    one_error_line(capsys, "calibkit", str(path), words)


# class -> (array file bytes, words) given to ``calibkit project``.
ARRAYS = {
    "empty file": (b"", "empty file"),
    "truncated": (GOOD_POINTS[:-4], "not a readable .npy array"),
    "no rows": (npy(np.zeros((0, 3))), "holds no rows"),
    "wrong count": (npy(np.zeros((2, 2))), "shape (..., 3)"),
    "wrong type": (npy(np.array(["a", "b", "c"])), "real numbers"),
    "complex numbers": (npy(np.zeros((2, 3), complex)), "real numbers"),
    "pickled objects": (npy(np.array([{"evil": 1}], dtype=object)), "not a readable .npy array"),
}


@pytest.mark.parametrize("case", ARRAYS, ids=list(ARRAYS))
def test_bad_points_array(case, tmp_path, capsys):
    content, words = ARRAYS[case]
    points, out = tmp_path / "points.npy", tmp_path / "uv.npy"
    points.write_bytes(content)
    assert main(["project", str(YAML), str(points), str(out)]) == 2
    one_error_line(capsys, "calibkit", str(points), words)
    assert not out.exists()


def test_pixels_of_the_wrong_count(tmp_path, capsys):
    pixels, out = tmp_path / "pixels.npy", tmp_path / "rays.npy"
    pixels.write_bytes(GOOD_POINTS)
    assert main(["unproject", str(YAML), str(pixels), str(out)]) == 2
    one_error_line(capsys, "calibkit", str(pixels), "shape (..., 2)")
    assert not out.exists()


# class -> (arguments after ``convert-model YAML``, words): options out of range.
CONVERT_OPTIONS = {
    "order zero": (["--to", "ocam", "--order", "0"], "--order: expected 2..12"),
    "order too high": (["--to", "ocam", "--order", "1000"], "--order: expected 2..12"),
    "negative field of view": (["--to", "eucm", "--fov", "-5"], "--fov"),
    "non-finite field of view": (["--to", "eucm", "--fov", "nan"], "--fov"),
    "unknown output format": (["--to", "eucm"], "unknown output format"),
}


@pytest.mark.parametrize("case", CONVERT_OPTIONS, ids=list(CONVERT_OPTIONS))
def test_bad_convert_model_option(case, tmp_path, capsys):
    extra, words = CONVERT_OPTIONS[case]
    out = tmp_path / ("camera.abc" if case == "unknown output format" else "camera.json")
    assert main(["convert-model", str(YAML), *extra, str(out)]) == 2
    one_error_line(capsys, "calibkit", words)
    assert not out.exists()


@pytest.mark.parametrize("square", ["nan", "inf", "-1"])
def test_synth_board_refuses_a_non_finite_or_negative_square(square, tmp_path, capsys):
    out = tmp_path / "boards"
    assert main(["synth-board", str(YAML), str(out), "--views", "1", "--pattern", "9x6", "--square", square]) == 2
    one_error_line(capsys, "calibkit", "--square", square)
    assert not out.exists()


def test_a_converted_ocam_model_writes_as_yaml(tmp_path, capsys):
    """convert-model to OCam then .yaml: numpy scalars of the fit were not YAML-safe (a traceback)."""
    out = tmp_path / "ocam.yaml"
    assert main(["convert-model", str(YAML), "--to", "ocam", str(out)]) == 0
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "ocam"


@pytest.fixture
def previous_output(tmp_path) -> tuple[Path, Path, bytes]:
    """``points.npy`` and an earlier ``uv.npy`` the failing run must leave as it was."""
    points, out = tmp_path / "points.npy", tmp_path / "out" / "uv.npy"
    points.write_bytes(GOOD_POINTS)
    out.parent.mkdir()
    out.write_bytes(b"earlier result")
    return points, out, out.read_bytes()


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC, errno.EACCES],
                         ids=["read-only", "full disk", "no permission"])
def test_unwritable_output_leaves_the_previous_one(code, previous_output, capsys, broken_disk):
    points, out, before = previous_output
    broken_disk(out.parent, code)
    assert main(["project", str(YAML), str(points), str(out)]) == 2
    one_error_line(capsys, "calibkit", str(out), f"cannot write ({os.strerror(code)})")
    assert out.read_bytes() == before and sorted(p.name for p in out.parent.iterdir()) == ["uv.npy"]


@pytest.mark.parametrize("where", ["folder", "parent is a file"])
def test_output_that_is_a_folder_or_under_a_file(where, previous_output, capsys):
    points, out, _before = previous_output
    target = out.parent if where == "folder" else out / "uv.npy"
    assert main(["project", str(YAML), str(points), str(target)]) == 2
    one_error_line(capsys, "calibkit", str(target), "cannot write")


def test_interrupted_write_leaves_the_previous_output(previous_output, capsys, monkeypatch):
    """Ctrl-C just before the rename that publishes the new file: exit 130, the earlier file and no temporary."""
    points, out, before = previous_output

    def interrupted(*_args):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "replace", interrupted)
    assert main(["project", str(YAML), str(points), str(out)]) == 130
    assert capsys.readouterr().err.strip() == "calibkit: interrupted"
    assert out.read_bytes() == before and sorted(p.name for p in out.parent.iterdir()) == ["uv.npy"]


@pytest.mark.parametrize("content, words", [
    (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"), (b'{"pairs": [', "not a readable JSON file"),
    (b'{"pairs": []}', "at least 6 are needed"),
    (json.dumps({"pairs": [{"pixel": [1, 2], "lidar": [math.nan, 0, 1]}] * 6}).encode(), "finite numbers"),
    (b'{"pairs": [], "pairs": []}', "'pairs' appears twice"),
], ids=["nested too deeply", "truncated", "empty", "non-finite", "duplicate key"])
def test_bad_extrinsics_pairs(content, words, tmp_path, capsys):
    pairs, out = tmp_path / "pairs.json", tmp_path / "extrinsics.json"
    pairs.write_bytes(content)
    assert main(["fit-extrinsics", "--camera", str(YAML), "--pairs", str(pairs), "--out", str(out)]) == 2
    one_error_line(capsys, "calibkit", str(pairs), words)
    assert not out.exists()


@pytest.fixture(scope="module")
def board_images(tmp_path_factory) -> dict[str, Path]:
    """Folders of images: ``plain`` (a PNG without a board), ``truncated`` (half a JPEG), ``junk`` (text named
    .png)."""
    import cv2

    root = tmp_path_factory.mktemp("boards")
    for name in ("plain", "truncated", "junk"):
        (root / name).mkdir()
    cv2.imwrite(str(root / "plain" / "plain.png"), np.full((120, 160), 128, np.uint8))
    ok, jpeg = cv2.imencode(".jpg", np.full((120, 160, 3), 90, np.uint8))
    (root / "truncated" / "half.jpg").write_bytes(jpeg.tobytes()[: len(jpeg) // 2])
    (root / "junk" / "not_an_image.png").write_text("hello")
    return {name: root / name for name in ("plain", "truncated", "junk")}


@pytest.mark.parametrize("options, words", [
    (["--square", "nan"], "--square must be positive"), (["--square", "-0.05"], "--square must be positive"),
    (["--fov", "nan"], "--fov must lie between 90 and 360"), (["--order", "1"], "--order must lie between 2 and 12"),
    (["--pattern", "9x9"], "no unique corner order"), (["--pattern", "9"], "--pattern"),
], ids=["non-finite square", "negative square", "non-finite fov", "order out of range", "square pattern",
        "pattern of wrong type"])
def test_fit_ocam_options(options, words, board_images, tmp_path, capsys):
    argv = {"--pattern": "9x6", "--square": "0.05"}
    argv.update(dict(zip(options[::2], options[1::2])))
    out = tmp_path / "calibration"
    assert main(["fit-ocam", str(board_images["plain"]), *[v for kv in argv.items() for v in kv], "--out",
                 str(out)]) == 2
    one_error_line(capsys, "calibkit", words)
    assert not out.exists()


@pytest.mark.parametrize("case", ["missing path", "empty folder", "not an image", "truncated image",
                                  "no usable board"])
def test_fit_ocam_inputs(case, board_images, tmp_path, capsys):
    source, words = {"missing path": (tmp_path / "nope", str(tmp_path / "nope")),
                     "empty folder": (tmp_path / "empty", str(tmp_path / "empty")),
                     "not an image": (board_images["junk"], "not_an_image.png: not a readable image"),
                     "truncated image": (board_images["truncated"], "half.jpg: not a readable image"),
                     "no usable board": (board_images["plain"], "usable board")}[case]
    if case == "empty folder":
        source.mkdir()
    out = tmp_path / "calibration"
    assert main(["fit-ocam", str(source), "--pattern", "9x6", "--square", "0.05", "--out", str(out)]) == 2
    one_error_line(capsys, "calibkit", words)
    assert not (out / "camera.json").exists()
