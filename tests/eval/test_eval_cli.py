"""``evalkit evaluate`` / ``leaderboard`` / ``preset``: files, strict JSON, exit codes, caching."""
from __future__ import annotations

import copy
import errno
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from eval_scenes import random_scene

import eval
from eval import cli

REPO = Path(__file__).resolve().parents[2]


def strict_json(path: Path):
    def refuse(token):
        raise AssertionError(f"{path.name} contains the non-JSON token {token}")
    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    config = eval.preset("dur360bev")
    gt, submission = random_scene(config, seed=31, n_samples=8)
    weaker = copy.deepcopy(submission)
    for boxes in weaker["results"].values():
        del boxes[::3]
    paths = {"gt": folder / "gt.json", "a": folder / "model_a.json", "b": folder / "model_b.json"}
    for key, content in (("gt", gt), ("a", submission), ("b", weaker)):
        paths[key].write_text(json.dumps(content))
    return folder, paths


def test_evaluate_writes_devkit_keys_in_strict_json(files, capsys):
    folder, paths = files
    out = folder / "run"
    code = cli.main(["evaluate", "--gt", str(paths["gt"]), "--pred", str(paths["a"]), "--preset", "dur360bev",
                     "--range-bands", "0,20,inf", "--out", str(out)])
    assert code == 0
    summary = strict_json(out / "metrics_summary.json")
    for key in ("mean_ap", "nd_score", "tp_errors", "tp_scores", "label_aps", "label_tp_errors", "mean_dist_aps",
                "eval_time", "cfg", "nds_variants", "sectors", "meta"):
        assert key in summary, key
    assert list(summary["sectors"]["subsets"]) == ["Front", "Left", "Back", "Right"]
    assert len(summary["range_bands"]["subsets"]) == 2
    expected = eval.evaluate(paths["gt"], paths["a"], preset="dur360bev")
    assert summary["nd_score"] == expected.nd_score
    assert summary["nds_variants"]["NDS_3"]["value"] == expected.nds_variants["NDS_3"]
    details = strict_json(out / "metrics_details.json")
    assert len(details) == 3 * 4 and len(details["car:2.0"]["precision"]) == 101
    assert "NDS:" in capsys.readouterr().out


@pytest.mark.parametrize("mutate,needle", [
    (lambda s: s["results"][next(iter(s["results"]))].append({"sample_token": "x"}), "field 'translation': missing"),
    (lambda s: s["results"].pop(next(iter(s["results"]))), "missing from the submission"),
    (lambda s: s.pop("meta"), "field 'meta'"),
])
def test_bad_submission_exits_2_with_one_line(files, tmp_path, mutate, needle):
    _folder, paths = files
    content = json.loads(paths["a"].read_text())
    mutate(content)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(content))
    completed = subprocess.run([sys.executable, "-m", "eval.cli", "evaluate", "--gt", str(paths["gt"]), "--pred",
                                str(bad), "--preset", "dur360bev", "--sectors", "0"], capture_output=True, text=True,
                               cwd=REPO)
    assert completed.returncode == 2
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("evalkit: error: ") and needle in lines[0], completed.stderr
    assert str(bad) in lines[0]


def listed_twice(content: dict) -> tuple[str, str]:
    token, boxes = next(iter(content["results"].items()))
    first = json.dumps({token: boxes[:1]})[1:-1]
    return json.dumps(content).replace('"results": {', '"results": {' + first + ", ", 1), \
        f"submission: key '{token}' appears twice in one object"


def nested_deeply(_content: dict) -> tuple[str, str]:
    return "[" * 100_000 + "]" * 100_000, "submission is not valid JSON: nested too deeply"


@pytest.mark.parametrize("rewrite", [listed_twice, nested_deeply])
def test_unreadable_submission_exits_2_with_one_line(files, tmp_path, rewrite):
    _folder, paths = files
    text, message = rewrite(json.loads(paths["a"].read_text()))
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    completed = subprocess.run([sys.executable, "-m", "eval.cli", "evaluate", "--gt", str(paths["gt"]), "--pred",
                                str(bad), "--preset", "dur360bev"], capture_output=True, text=True, cwd=REPO)
    assert completed.returncode == 2
    lines = completed.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"evalkit: error: {bad}: {message}"), completed.stderr


def test_missing_and_invalid_files_exit_2(files, tmp_path, capsys):
    _folder, paths = files
    assert cli.main(["evaluate", "--gt", str(tmp_path / "none.json"), "--pred", str(paths["a"])]) == 2
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    assert cli.main(["evaluate", "--gt", str(paths["gt"]), "--pred", str(broken), "--preset", "dur360bev"]) == 2
    err = capsys.readouterr().err
    assert "none.json: cannot read ground truth" in err and "broken.json: submission is not valid JSON" in err


def test_leaderboard_tables_plots_and_cache(files, monkeypatch):
    folder, paths = files
    out = folder / "board"
    args = ["leaderboard", "--gt", str(paths["gt"]), "--preset", "dur360bev", str(paths["b"]), str(paths["a"]),
            "--names", "Weak,Strong", "--out", str(out)]
    assert cli.main(args) == 0
    markdown = (out / "leaderboard.md").read_text()
    rows = [line for line in markdown.splitlines() if line.startswith("| Strong") or line.startswith("| Weak")]
    assert rows[0].startswith("| Strong")  # ranked by NDS_3, the Dur360BEV primary metric
    strong = eval.evaluate(paths["gt"], paths["a"], preset="dur360bev", sectors=4)
    weak = eval.evaluate(paths["gt"], paths["b"], preset="dur360bev", sectors=4)
    assert strong.nds_variants["NDS_3"] > weak.nds_variants["NDS_3"]
    assert f"**{strong.mean_ap:.3f}**" in rows[0] and f"<u>{weak.mean_ap:.3f}</u>" in rows[1]
    html_text = (out / "leaderboard.html").read_text()
    assert f"<b>{strong.mean_ap:.3f}</b>" in html_text
    csv_lines = (out / "leaderboard.csv").read_text().splitlines()
    assert csv_lines[0].startswith("Method,mAP,NDS,NDS₋ᵥ,mATE,mASE,mAOE")
    assert float(csv_lines[1].split(",")[1]) == strong.mean_ap
    sectors = (out / "sectors.md").read_text()
    assert f"{100 * strong.sectors['Front'].nds_variants['NDS_3']:.2f}" in sectors
    for name in ("tp_errors.png", "sectors.png", "pr_car.png", "pr_cyclist.png", "pr_pedestrian.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert len(list((out / ".cache").glob("*.json"))) == 2

    def refuse(*_args, **_kwargs):
        raise AssertionError("cached submissions must not be evaluated again")

    monkeypatch.setattr("eval.leaderboard.evaluate", refuse)
    before = markdown
    assert cli.main(args) == 0
    assert (out / "leaderboard.md").read_text() == before


def test_leaderboard_pages_have_a_heading_the_nds_definition_one_order_and_no_bold_on_ties(files):
    """Two identical submissions tie everywhere: nothing is bold or underlined; the sectors page lists the methods
    in the main table's order; the pages define their NDS and link every plot."""
    folder, paths = files
    out = folder / "board-ties"
    twin = folder / "model_a_again.json"
    twin.write_bytes(paths["a"].read_bytes())
    assert cli.main(["leaderboard", "--gt", str(paths["gt"]), "--preset", "dur360bev", str(paths["a"]),
                     str(twin), str(paths["b"]), "--names", "A,A again,B", "--sectors", "4",
                     "--out", str(out)]) == 0
    page = (out / "leaderboard.html").read_text()
    assert "<h1>dur360bev leaderboard (ranked by NDS_3)</h1>" in page
    assert "NDS = (3·mAP + Σ(1 − min(1, e)))/6 over e in {mATE, mASE, mAOE}: NDS₃ of the dur360bev" in page
    assert "<b>" not in page.split("<tbody>")[1].split("<tr><th>B</th>")[0]  # A and A again tie: no bold
    for plot in ["tp_errors.png", "sectors.png", "sectors.html", *(p.name for p in out.glob("pr_*.png"))]:
        assert f'href="{plot}"' in page, plot
    main_order = [line.split("|")[1].strip() for line in (out / "leaderboard.md").read_text().splitlines()
                  if line.startswith("| A") or line.startswith("| B")]
    sector_order = [line.split("|")[1].strip() for line in (out / "sectors.md").read_text().splitlines()
                    if line.startswith("| A") or line.startswith("| B")]
    assert main_order == sector_order and len(main_order) == 3
    assert "<h1>Angular-stratified NDS_3 (%)</h1>" in (out / "sectors.html").read_text()


def test_preset_command_prints_the_config(capsys):
    assert cli.main(["preset", "fisheye3dod"]) == 0
    config = json.loads(capsys.readouterr().out)
    assert config["class_range"]["Pedestrian"] == 36 and config["mean_ap_weight"] == 3
    assert math.isclose(config["min_recall"], 0.1)


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC], ids=["read-only", "full disk"])
@pytest.mark.parametrize("command", ["evaluate", "leaderboard"])
def test_unwritable_out_is_one_line_naming_the_file(command, code, files, tmp_path, capsys, broken_disk):
    _, paths = files
    out = tmp_path / "out"
    broken_disk(out, code)
    inputs = ["--pred", str(paths["a"])] if command == "evaluate" else [str(paths["a"])]
    assert cli.main([command, "--gt", str(paths["gt"]), "--preset", "dur360bev", *inputs, "--out", str(out)]) == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert message.startswith(f"evalkit: error: {out}") and message.endswith(f"cannot write ({os.strerror(code)})")
