"""Corner detection on real Ricoh Theta S photos (tests/data/theta-s, see PROVENANCE.md) against OpenCV's own
detectors on the same files: calibkit finds the board wherever any of them does, at the same corners."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import calibkit
from calibkit.fit.corners import detect_corners
from calibkit.cli import main
from calibkit.fit.pipeline import detect_all

DATA = Path(__file__).resolve().parents[1] / "data" / "theta-s"
# frame: the first detector of calibkit's cascade that finds its board
FRAMES = {"front0001.png": "sb", "front0017.png": "sb-exhaustive", "front0021.png": "classic",
          "back0039.png": "sb-exhaustive"}
PATTERN = (8, 5)
EXHAUSTIVE = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
CLASSIC = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE


def grey(name: str) -> np.ndarray:
    return cv2.imread(str(DATA / name), cv2.IMREAD_GRAYSCALE)


def opencv_corners(image: np.ndarray):
    """OpenCV's corners (M, 2) of the board in ``image`` (SB exhaustive, else classic + cornerSubPix), or None."""
    found, corners = cv2.findChessboardCornersSB(image, PATTERN, flags=EXHAUSTIVE)
    if not found:
        found, corners = cv2.findChessboardCorners(image, PATTERN, flags=CLASSIC)
        if found:
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
            corners = cv2.cornerSubPix(image, corners, (3, 3), (-1, -1), criteria)
    return corners.reshape(-1, 2).astype(float) if found else None


@pytest.mark.parametrize("name", FRAMES)
def test_every_board_opencv_finds_is_found_at_the_same_corners(name):
    image = grey(name)
    reference = opencv_corners(image)
    assert reference is not None  # the vendored frames all show a whole board that OpenCV can find
    found = detect_corners(image, PATTERN, calibkit.OCam.equidistant(640, 640, 200.0))
    assert found.corners is not None, found.reason
    assert found.method == FRAMES[name]
    # The same grid, in OpenCV's order or reversed (calibkit fixes the half-turn ambiguity by the dark square):
    # a shifted or mis-ordered grid would be a whole square (~20 px) off.  Single corners differ by up to ~3 px
    # where a square is weakly lit (the two sub-pixel refiners disagree there; the fit refines them again).
    distance = min((np.linalg.norm(corners - reference, axis=1) for corners in (found.corners, found.corners[::-1])),
                   key=np.max)
    spacing = np.linalg.norm(np.diff(reference.reshape(5, 8, 2), axis=1), axis=-1).min()
    assert distance.max() < 0.25 * spacing and np.median(distance) < 0.5


def test_the_frames_are_the_ones_opencvs_fast_mode_misses():
    """Why boards were lost: SB without CALIB_CB_EXHAUSTIVE (the old detector) misses three of the four boards;
    the classic detector is the only one that finds the board of front0021."""
    fast = [cv2.findChessboardCornersSB(grey(n), PATTERN, flags=cv2.CALIB_CB_ACCURACY)[0] for n in FRAMES]
    exhaustive = [cv2.findChessboardCornersSB(grey(n), PATTERN, flags=EXHAUSTIVE)[0] for n in FRAMES]
    assert fast == [True, False, False, False] and exhaustive == [True, True, False, True]


def test_dual_frames_find_both_lenses_in_parallel(tmp_path):
    """Raw Theta S layout (left: front turned counter-clockwise, right: back turned clockwise), 2 worker
    processes: each lens half is found, as OpenCV finds it in the upright image."""
    files = []
    for k, (left, right) in enumerate((("front0017.png", "back0039.png"), ("front0021.png", "back0039.png"))):
        frame = np.hstack([cv2.rotate(grey(left), cv2.ROTATE_90_COUNTERCLOCKWISE),
                           cv2.rotate(grey(right), cv2.ROTATE_90_CLOCKWISE)])
        files.append(tmp_path / f"dual_{k}.png")
        cv2.imwrite(str(files[-1]), frame)
    detections, size = detect_all(files, PATTERN, dual=True, fov_deg=200.0, progress=False, workers=2)
    assert size == (640, 640)
    for lens in ("front", "rear"):
        assert [d.corners is not None for _, d in detections[lens]] == [True, True], lens


def fit_ocam_cli(*arguments) -> int:
    return main(["fit-ocam", *map(str, arguments), "--pattern", "8x5", "--square", "0.03"])


def test_bad_input_is_one_line_exit_2_with_per_image_reasons_in_the_report(tmp_path, capsys):
    """An empty folder, a set where every view is rejected, and dual frames where one lens sees no board."""
    empty = tmp_path / "empty"
    empty.mkdir()
    assert fit_ocam_cli(empty, "--out", tmp_path / "o") == 2
    assert capsys.readouterr().err.strip() == f"calibkit: error: no images (.bmp, .jpeg, .jpg, .png, .tif, .tiff) " \
                                              f"found in {empty}"
    blank = tmp_path / "blank"
    blank.mkdir()
    for k in range(3):  # a grey wall with sensor noise: nothing to find
        cv2.imwrite(str(blank / f"wall_{k}.png"), np.random.default_rng(k).normal(120, 3, (200, 200)).astype(np.uint8))
    out = tmp_path / "out_blank"
    assert fit_ocam_cli(blank, "--out", out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("calibkit: error: camera: 0 usable board views found in 3 images, at least 3 are needed "
                       f"(why each image was rejected: {out}/report.html)") and "Traceback" not in "".join(err)
    report = (out / "report.html").read_text()
    assert all(f"wall_{k}.png: no complete 8x5 board found" in report for k in range(3))
    dual = tmp_path / "dual"
    dual.mkdir()
    for name in ("front0001.png", "front0017.png", "back0039.png"):  # boards in the left half only
        frame = np.hstack([cv2.rotate(grey(name), cv2.ROTATE_90_COUNTERCLOCKWISE), np.full((640, 640), 120, np.uint8)])
        cv2.imwrite(str(dual / name), frame)
    out = tmp_path / "out_dual"
    assert fit_ocam_cli(dual, "--dual-fisheye", "--out", out) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "calibkit: error: front: 0 usable board views found in 3 images, at least 3 are needed (why each image was "
        f"rejected: {out}/report.html)")
    report = (out / "report.html").read_text()
    assert "rear: 3 usable views of 3" in report and "front: 0 usable views of 3" in report
    assert "front0017.png: board found (sb-exhaustive)" in report
