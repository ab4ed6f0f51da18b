"""Calibration file reading and writing: every format round-trips; malformed files name the file and line."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest

import calibkit
from calib_cameras import KITTI360_YAMLS, OCAM_FILES, synthetic_cameras
from calibkit import CalibrationError


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
@pytest.mark.parametrize("name, camera", list(synthetic_cameras().items()) +
                         [("kitti360", calibkit.load_camera(KITTI360_YAMLS[0], tangential=False))])
def test_project_format_round_trip(tmp_path, name, camera, suffix):
    path = tmp_path / f"camera{suffix}"
    camera.save(path)
    assert calibkit.load_camera(path) == camera
    assert camera.to_dict()["conventions"]["camera_frame"] == "x right, y down, z forward"


def test_kitti360_yaml_reads_all_parameters():
    camera = calibkit.load_camera(KITTI360_YAMLS[0])
    assert camera.model == "mei" and camera.size == (1400, 1400) and camera.tangential
    assert camera.xi == 2.2134047507854890 and camera.k2 == 1.6548773243373522 and camera.v0 == 705.76498308221585
    assert not calibkit.load_camera(KITTI360_YAMLS[0], tangential=False).tangential


def kitti_text():
    return KITTI360_YAMLS[0].read_text()


def ocam_text():
    return next(path for path in OCAM_FILES if path.stem.startswith("renmengqisheng")).read_text()


MALFORMED = {
    # name: (file name, text, expected line, expected words)
    "yaml_truncated": ("image_02.yaml", kitti_text().split("projection_parameters")[0], None, "projection_parameters"),
    "yaml_nan": ("image_02.yaml", kitti_text().replace("1.3363220825849971e+03", ".nan"), 14, "gamma1"),
    "yaml_negative_focal": ("image_02.yaml", kitti_text().replace("gamma2: 1.3", "gamma2: -1.3"), 15, "gamma2"),
    "yaml_unknown_model": ("image_02.yaml", kitti_text().replace("MEI", "SUPERFISH"), 2, "model_type"),
    "yaml_not_a_number": ("image_02.yaml", kitti_text().replace("u0: 7.1694323510126321e+02", "u0: left"), 16, "u0"),
    "ocam_truncated": ("calib_results.txt", "\n".join(ocam_text().split("\n")[:10]), None, "center"),
    "ocam_wrong_count": ("calib_results.txt", ocam_text().replace("\n5 ", "\n6 ", 1), 3, "ss"),
    "ocam_nan": ("calib_results.txt", ocam_text().replace("0.996974", "nan"), 15, "affine"),
    "ocam_positive_a0": ("calib_results.txt", ocam_text().replace("5 -7.463674e+02", "5 7.463674e+02"), 3, "a0"),
    "json_unknown_model": ("camera.json", '{"model": "fisheye9000", "width": 10, "height": 10, "parameters": {}}',
                           1, "model"),
    "json_negative_focal": ("camera.json", '{"model": "eucm", "width": 10, "height": 10,\n "parameters": {"fx": -1, '
                            '"fy": 1, "cx": 5, "cy": 5, "alpha": 0.5, "beta": 1}}', 2, "fx"),
    "json_missing_parameter": ("camera.json", '{"model": "eucm", "width": 10, "height": 10, "parameters": {}}',
                               None, "missing"),
    "json_syntax": ("camera.json", '{"model": "eucm",\n "width": 10,,}', 2, "JSON"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_files_name_file_line_and_field(tmp_path, case):
    name, text, line, words = MALFORMED[case]
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(CalibrationError) as error:
        calibkit.load_camera(path)
    message = str(error.value)
    assert message.startswith(str(path)), message
    if line is not None:
        assert message.startswith(f"{path}:{line}:"), message
    assert words in message, message


def test_cli_reports_bad_file_in_one_line_with_exit_code_2(tmp_path):
    path = tmp_path / "image_02.yaml"
    path.write_text(MALFORMED["yaml_nan"][1])
    result = subprocess.run([sys.executable, "-m", "calibkit.cli", "info", str(path)], capture_output=True,
                            text=True)
    assert result.returncode == 2
    assert result.stdout == ""
    assert re.fullmatch(rf"calibkit: error: {re.escape(str(path))}:14: gamma1: [^\n]*\n", result.stderr)


def test_atomic_writes_get_the_usual_file_mode(tmp_path):
    import os
    import stat

    from calibkit.cli_support import atomic_write_text

    previous = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "out.txt", "x\n")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "out.txt").stat().st_mode) == 0o644
    assert [path.name for path in tmp_path.iterdir()] == ["out.txt"]
