"""The demo pipeline at its smallest size: every step runs and leaves sane artefacts."""
from __future__ import annotations

import json
import math
import re

import calibkit
from fusion.demo import NO_CAMERA, WEAK, main


def test_quick_demo_runs_every_step(tmp_path, capsys):
    out = tmp_path / "demo-output"
    assert main(["--size", "quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    total = re.findall(r"^\[\d+/(\d+)\] ", printed, flags=re.M)[-1]
    announced = [int(n) for n in re.findall(rf"^\[(\d+)/{total}\] ", printed, flags=re.M)]
    assert announced == list(range(1, int(total) + 1))
    assert (out / "fov.png").stat().st_size > 10_000 and (out / "rig_summary.json").is_file()
    # the dual-fisheye calibration recovers the simulated 203° lenses' centre
    truth = calibkit.OCam.equidistant(640, 640, 203.0)
    for lens in ("front", "rear"):
        fitted = calibkit.load_camera(out / "calibration" / f"camera_{lens}.json")
        assert abs(fitted.xc - truth.xc) < 0.5 and abs(fitted.yc - truth.yc) < 0.5
    assert (out / "calibration" / "report.html").is_file() and (out / "calibration" / "rig.json").is_file()
    for name in ("kitti360", "dur360bev", "fisheye3dod"):
        assert json.loads((out / "work" / f"store-{name}" / "conversion_report.json").read_text())["samples"] > 0
    summary = json.loads((out / "summary.json").read_text())
    ranking = summary["leaderboard (best first)"]
    assert len(ranking) == 5 and NO_CAMERA in ranking
    assert ranking.index(WEAK) > ranking.index("GA-HF (C)")  # below the GA-HF submission it was made from
    assert math.isfinite(summary["GA-HF camera contribution (NDS, full minus camera BEV zeroed)"])
    assert "init from" in printed and "tensors loaded" in printed  # GA-HF started from the CenterPoint run
    # the calibration steps meet their targets against the simulators' truth
    board = summary["board extrinsics vs truth"]
    assert board["rotation_error_deg"] < 0.5 and board["translation_error_cm"] < 1.0
    for errors in summary["Dur360BEV fill-in extrinsics vs truth"].values():
        assert errors["rotation_error_deg"] < 0.6 and errors["translation_error_cm"] < 3.0
    for lens in ("front", "rear"):
        assert summary["lens fit vs truth"][lens]["principal_point_error_px"] < 0.5
    submission = json.loads((out / "work" / "results_ga_hf_c.json").read_text())
    assert len(submission["results"]) > 0
    for figure in ("leaderboard/sectors.png", "attention.png", "qualitative.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    page = (out / "index.html").read_text()
    assert "leaderboard/leaderboard.html" in page and "attention.png" in page
    assert "leaderboard/sectors.html" in page and "leaderboard/tp_errors.png" in page and "leaderboard/pr_car.png" in page
    # the index is a table of checks against targets, with rounded figures (no raw JSON)
    rows = {row["check"]: row for row in summary["checks"]}
    assert rows["LiDAR-camera extrinsics (board): rotation"]["passed"] is (board["rotation_error_deg"] < 0.5)
    assert rows["leaderboard ranks the weak submission below the model it was made from"]["passed"] is True
    assert f"{sum(r['passed'] for r in rows.values())} of {len(rows)} checks pass" in page
    assert not re.search(r"\d\.\d{7,}", page)
    assert (out / "extrinsics" / "report.html").is_file() and list((out / "extrinsics").glob("overlay_*.png"))
    calibration = json.loads((out / "dur360bev_calibration.json").read_text())
    assert set(calibration["cameras"]) == {"CAM_FRONT", "CAM_BACK"}
