"""``evalkit leaderboard --layout paper-...``: the paper's Tables 1-5 from submissions (rows, columns, values and
marks)."""
from __future__ import annotations

import copy
import json

import pytest
from eval_scenes import random_scene

import eval
from eval import cli
from eval.leaderboard import Entry
from eval.paper_tables import Table, marks, row_of


def _weaker(submission: dict, keep_every: int) -> dict:
    """The submission with every ``keep_every``-th box of each sample dropped."""
    weaker = copy.deepcopy(submission)
    for boxes in weaker["results"].values():
        del boxes[::keep_every]
    return weaker


@pytest.fixture(scope="module")
def kitti360_files(tmp_path_factory):
    """KITTI-360 GT and submissions ``strong``, ``medium``, ``weak``, and copies of the last two (ties)."""
    folder = tmp_path_factory.mktemp("paper")
    gt, strong = random_scene(eval.preset("kitti360"), seed=5, n_samples=6)
    paths = {"gt": folder / "gt.json"}
    paths["gt"].write_text(json.dumps(gt))
    for name, content in (("strong", strong), ("medium", _weaker(strong, 3)), ("weak", _weaker(strong, 2))):
        paths[name] = folder / f"{name}.json"
        paths[name].write_text(json.dumps(content))
    for name in ("medium", "weak"):  # the same submission under a second name (one file is refused twice)
        paths[f"{name} again"] = folder / f"{name}_again.json"
        paths[f"{name} again"].write_bytes(paths[name].read_bytes())
    return folder, paths


def _board(paths, preset, names, submissions, layout, out, sectors="4"):
    args = ["leaderboard", "--gt", str(paths["gt"]), "--preset", preset, "--sectors", sectors,
            *[str(paths[s]) for s in submissions], "--names", ",".join(names), "--out", str(out), "--layout", layout]
    assert cli.main(args) == 0
    return [line for line in (out / f"{layout}.md").read_text().splitlines() if line.startswith("| ")]


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_kitti360_layout_groups_rows_by_modality_with_the_papers_columns(kitti360_files, tmp_path):
    _, paths = kitti360_files
    lines = _board(paths, "kitti360", ["ga_hf_c", "centerpoint", "dap_bevdet", "my_model"],
                   ["strong", "medium", "weak", "weak again"], "paper-kitti360", tmp_path)
    assert _cells(lines[0]) == ["Model", "Modality", "Coord.", "mAP", "NDS", "NDS₋ᵥ", "mATE", "mASE", "mAOE", "mAVE",
                                "AP car", "AP bus"]
    rows = [_cells(line) for line in lines[1:]]
    # F first, then L (the uncatalogued name takes its modality from the submission's meta: LiDAR only), then L+F
    assert [row[:3] for row in rows] == [["DAP-BEVDet", "F", "polar"], ["CenterPoint", "L", "cart."],
                                         ["my_model", "L", "–"], ["GA-HF (C)", "L+F", "hybrid"]]
    strong = eval.evaluate(paths["gt"], paths["strong"], preset="kitti360")
    medium = eval.evaluate(paths["gt"], paths["medium"], preset="kitti360")
    assert strong.mean_ap > medium.mean_ap
    assert rows[3][3] == f"**{strong.mean_ap:.3f}**" and rows[1][3] == f"<u>{medium.mean_ap:.3f}</u>"
    assert rows[3][4] == f"**{strong.nds_variants['NDS_4']:.3f}**"  # KITTI-360's NDS is NDS_4 (no mAAE)
    assert rows[3][5].strip("*") == f"{strong.nds_variants['NDS_3']:.3f}"
    assert rows[3][10].strip("*<u>/") == f"{strong.mean_dist_aps['car']:.3f}"
    assert rows[0][3:] == rows[2][3:]  # the same submission under two names: the same cells


def test_a_shared_best_value_is_not_bold_and_the_next_one_is_underlined():
    entries = [Entry(name, {}, {}) for name in ("a", "b", "c")]
    table = Table(["Model", "mAP", "mATE"], [["a", 0.5004, 0.3], ["b", 0.4996, 0.2], ["c", 0.4, 0.2]],
                  {"mAP": True, "mATE": False})
    assert marks(table) == {(2, "mAP"): 2, (0, "mATE"): 2}  # 0.500 shown twice: no bold; 0.200 shared: no bold
    assert row_of(entries[0]).label == "a"


def test_polar_and_fusion_ablation_layouts(kitti360_files, tmp_path):
    _, paths = kitti360_files
    lines = _board(paths, "kitti360", ["dap_bevdet_large", "bevdet", "dap_bevdet", "da_bevdet"],
                   ["strong", "weak", "medium", "weak again"], "paper-polar-ablation", tmp_path / "polar")
    assert _cells(lines[0]) == ["Model Config", "D.A.", "Polar", "mAP", "NDS", "AP car"]
    assert [_cells(line)[:3] for line in lines[1:]] == [["BEVDet", "-", "-"], ["DAP-BEVDet", "✓", "✓"],
                                                         ["DA-BEVDet", "✓", "-"], ["DAP-BEVDet (Large)", "✓", "✓"]]
    assert _cells(lines[4])[3].startswith("**") and _cells(lines[2])[3].startswith("<u>")
    lines = _board(paths, "kitti360", ["ga_hf_c", "ga_hf_se", "ga_hf_concat", "ga_hf_gated", "ga_hf_crossattn"],
                   ["strong", "medium", "weak", "weak again", "medium again"], "paper-fusion-ablation",
                   tmp_path / "fusion")
    assert _cells(lines[0]) == ["Fusion Strategy", "mAP", "NDS", "mAOE"]
    assert [_cells(line)[0] for line in lines[1:]] == ["Concat.", "SELayer", "Gated-Attn.", "Cross-Attn.", "DA-WCM"]
    assert _cells(lines[5])[1].startswith("**")
    assert not any(_cells(line)[1].startswith("<u>") for line in lines[1:])  # the second place is shared


def test_sectors_layout_in_the_papers_order_with_gains_over_lidar_only(kitti360_files, tmp_path):
    _, paths = kitti360_files
    lines = _board(paths, "kitti360", ["ga_hf_t", "transfusion_l", "dap_bevdet"], ["strong", "medium", "weak"],
                   "paper-sectors", tmp_path)
    assert _cells(lines[0]) == ["Method", "Right", "Front", "Left", "Back"]
    rows = [_cells(line) for line in lines[1:]]
    assert [row[0] for row in rows] == ["DAP-BEVDet", "TransFusion-L", "GA-HF (T)"]
    strong = eval.evaluate(paths["gt"], paths["strong"], preset="kitti360", sectors=4)
    medium = eval.evaluate(paths["gt"], paths["medium"], preset="kitti360", sectors=4)
    for column, sector in enumerate(("Right", "Front", "Left", "Back"), start=1):
        ours = round(100 * strong.sectors[sector].nds_variants["NDS_4"], 2)
        lidar = round(100 * medium.sectors[sector].nds_variants["NDS_4"], 2)
        arrow = "↑" if ours >= lidar else "↓"
        assert rows[2][column].strip("*<u>/") == f"{ours:.2f} ({abs(ours - lidar):.2f}{arrow})"
        assert "(" not in rows[1][column] and "(" not in rows[0][column]


def test_sectors_layout_without_sectors_is_one_line_exit_2(kitti360_files, tmp_path, capsys):
    _, paths = kitti360_files
    assert cli.main(["leaderboard", "--gt", str(paths["gt"]), "--preset", "kitti360", "--sectors", "0",
                     str(paths["strong"]), "--names", "ga_hf_t", "--out", str(tmp_path), "--layout",
                     "paper-sectors"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--sectors 4" in err


def test_cross_dataset_layout_collects_one_block_per_dataset(tmp_path):
    paths = {}
    for preset, seed in (("fisheye3dod", 7), ("dur360bev", 8)):
        gt, strong = random_scene(eval.preset(preset), seed=seed, n_samples=6)
        for name, content in (("gt", gt), ("strong", strong), ("weak", _weaker(strong, 2))):
            paths[name] = tmp_path / f"{preset}-{name}.json"
            paths[name].write_text(json.dumps(content))
        lines = _board(paths, preset, ["transfusion_l", "dap_bevdet_r18"], ["strong", "weak"], "paper-cross-dataset",
                       tmp_path / "board")
    rows = [_cells(line) for line in lines[1:]]
    assert _cells(lines[0]) == ["Dataset", "Model", "mAP", "NDS₋ᵥ", "mAOE"]
    assert [row[:2] for row in rows] == [["Fisheye3DOD", "DAP-BEVDet‡ (F)"], ["Fisheye3DOD", "TransFusion-L (L)"],
                                         ["Dur360BEV", "DAP-BEVDet‡ (F)"], ["Dur360BEV", "TransFusion-L (L)"]]
    assert rows[1][2].startswith("**") and rows[3][2].startswith("**")  # best per dataset, bold only
    assert not any("<u>" in cell for row in rows for cell in row)
    strong = eval.evaluate(paths["gt"], paths["strong"], preset="dur360bev")
    assert rows[3][3].strip("*") == f"{strong.nds_variants['NDS_3']:.3f}"
