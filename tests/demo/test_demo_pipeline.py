"""The demo pipeline at its smallest size: every step runs and leaves sane artefacts."""
from __future__ import annotations

import json

import calibkit
from fusion.demo import main


def test_quick_demo_runs_every_step(tmp_path, capsys):
    out = tmp_path / "demo-output"
    assert main(["--size", "quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "[14/14] evalkit leaderboard" in printed
    assert (out / "fov.png").stat().st_size > 10_000 and (out / "rig_summary.json").is_file()
    # the dual-fisheye calibration recovers the simulated 203° lenses' centre
    truth = calibkit.OCam.equidistant(640, 640, 203.0)
    for lens in ("front", "rear"):
        fitted = calibkit.load_camera(out / "calibration" / f"camera_{lens}.json")
        assert abs(fitted.xc - truth.xc) < 0.5 and abs(fitted.yc - truth.yc) < 0.5
    assert (out / "calibration" / "report.html").is_file() and (out / "calibration" / "rig.json").is_file()
    rows = [line for line in (out / "leaderboard" / "leaderboard.md").read_text().splitlines()
            if line.startswith("| ") and not line.startswith("| Method")]
    assert len(rows) == 4 and any("weak" in row for row in rows)
    summary = json.loads((out / "work" / "results_ga_hf_c.json").read_text())
    assert len(summary["results"]) > 0
    assert (out / "leaderboard" / "sectors.png").read_bytes()[:4] == b"\x89PNG"
