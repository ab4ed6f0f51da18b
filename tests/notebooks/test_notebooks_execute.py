"""The walkthrough notebooks (notebooks/*.ipynb) run top to bottom and reach their documented results.

Each notebook runs in a fresh ``python3`` kernel of this interpreter, writes into its own ``GAHF_NOTEBOOK_WORKDIR``
and leaves its key numbers in ``results.json`` there; the assertions compare them with independent references
(the simulator's lens, board and box truth, the real KITTI-360 extrinsics, the perfect-submission score).
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
CELL_TIMEOUT_S = 300


def execute(name: str, workdir: Path) -> dict:
    """Run ``notebooks/NAME.ipynb`` in a fresh kernel and return its ``results.json``."""
    notebook = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    previous = os.environ.get("GAHF_NOTEBOOK_WORKDIR")
    os.environ["GAHF_NOTEBOOK_WORKDIR"] = str(workdir)
    try:
        NotebookClient(notebook, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                       resources={"metadata": {"path": str(workdir)}}).execute()
    finally:
        if previous is None:
            os.environ.pop("GAHF_NOTEBOOK_WORKDIR")
        else:
            os.environ["GAHF_NOTEBOOK_WORKDIR"] = previous
    results = json.loads((workdir / "results.json").read_text())
    assert results["python"]["prefix"] == sys.prefix  # the kernel ran in this environment (the project's venv)
    return results


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.stem)
def test_committed_without_outputs(path):
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert code and all(not cell.outputs and cell.execution_count is None for cell in code)


def test_all_four_walkthroughs_present():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == [
        "01_calibration", "02_conversion", "03_training", "04_leaderboard"]


def test_calibration_notebook(tmp_path):
    results = execute("01_calibration", tmp_path)
    for lens in ("front", "rear"):
        assert results["principal_point_error_px"][lens] < 0.3
        assert results["rms_px"][lens] < 0.2
        assert results["max_ray_error_deg"][lens] < 0.2
    assert results["extrinsic_rotation_error_deg"] < 0.1
    assert results["extrinsic_translation_error_m"] < 0.01
    assert (tmp_path / "calibration" / "calib_results_front.txt").is_file()


def test_conversion_notebook(tmp_path):
    results = execute("02_conversion", tmp_path)
    assert results["check_problems"] == []
    assert results["tables"]["sample"] == results["simulated_frames"] == 6
    assert 0 < results["boxes_in_sample"] <= results["simulated_boxes_in_frame"]
    assert results["max_centre_error_m"] < 1e-3  # store + reader reproduce the simulator's box centres
    assert results["centres_in_image"] > 0


def test_training_notebook(tmp_path):
    results = execute("03_training", tmp_path)
    assert results["loss_rows"] == results["steps_requested"] and results["losses_finite"]
    assert Path(results["attention_png"]).read_bytes()[:4] == b"\x89PNG"
    assert results["checkpoint_bytes"] > 100_000
    low, high = results["attention_range"]  # a sigmoid map on the model's BEV grid
    assert 0 < low <= high < 1 and results["attention_grid_matches"]
    health = results["camera_health"]  # the camera-stream diagnostics and contributions, all measured
    for key in ("camera/depth_entropy", "camera/depth_error", "camera/depth_error_constant",
                "camera_contribution/NDS", "lidar_contribution/NDS"):
        assert key in health and health[key] == health[key], key
    assert results["ablated_meta"]["ablation"] == "camera" and results["ablated_meta"]["use_camera"] is False


def test_leaderboard_notebook(tmp_path):
    results = execute("04_leaderboard", tmp_path)
    assert results["exact_mean_ap"] == pytest.approx(1.0, abs=1e-9)  # the ground truth scores perfectly
    assert results["exact_nd_score"] == pytest.approx(1.0, abs=1e-4)
    assert results["ranking"][0] == "exact" and results["ranking"][-1] == "moved 3 m"
    nds = results["nds"]
    assert nds["exact"] > nds["jittered"] > nds["moved 3 m"] and nds["exact"] > nds["40 % missed"]
    sectors = results["sectors"]  # per-sector NDS in percent, classes with ground truth in the sector
    assert len(sectors["exact"]) == 4 and all(v == pytest.approx(100.0, abs=0.01) for v in sectors["exact"].values())
    assert all(sectors["moved 3 m"][s] < sectors["jittered"][s] for s in sectors["exact"])
