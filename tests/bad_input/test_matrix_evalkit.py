"""``evalkit evaluate`` / ``leaderboard`` over the bad-input classes: the ground truth (a store, or a GT JSON whose
box fields tests/eval/test_eval_validation.py covers), the submission, the configuration, the options and the
output folder. Each row: exit 2, one line naming the file and field, no traceback, earlier output untouched.

Not applicable: *path escape* of a submission or configuration (they name no other file; a store's filenames are the
store rows, and eval reads no sensor file); ``preset`` takes only a name out of a fixed choice (argparse refuses the
rest in one line).
"""
from __future__ import annotations

import errno
import json
import math
import os
import sys
from pathlib import Path

import pytest
from matrix import SPLIT_DAMAGE, STORE_DAMAGE, VERSION, copy_store, one_error_line, tree_digest

import eval as evaluation
from eval.cli import main

sys.path.append(str(Path(__file__).resolve().parents[1] / "eval"))
from eval_scenes import random_scene  # noqa: E402

PRESET = "dur360bev"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A GT JSON and a submission of 3 samples."""
    folder = tmp_path_factory.mktemp("eval-files")
    gt, submission = random_scene(evaluation.preset(PRESET), seed=7, n_samples=3)
    paths = {"gt": folder / "gt.json", "pred": folder / "pred.json"}
    paths["gt"].write_text(json.dumps(gt))
    paths["pred"].write_text(json.dumps(submission))
    return paths


@pytest.fixture(scope="module")
def store_pred(tiny_store, tmp_path_factory) -> Path:
    """An empty-box submission of the tiny store's kitti360_val split."""
    tables = tiny_store / VERSION
    scenes = {s["token"]: s["name"] for s in json.loads((tables / "scene.json").read_text())}
    val = set(json.loads((tables / "splits.json").read_text())["kitti360_val"])
    tokens = [s["token"] for s in json.loads((tables / "sample.json").read_text()) if scenes[s["scene_token"]] in val]
    path = tmp_path_factory.mktemp("eval-store") / "pred.json"
    path.write_text(json.dumps({"meta": {"use_lidar": True}, "results": {t: [] for t in tokens}}))
    return path


def evaluate_store(store: Path, pred: Path) -> int:
    return main(["evaluate", "--gt", str(store), "--split", "kitti360_val", "--pred", str(pred), "--preset",
                 "kitti360", "--sectors", "0"])


def test_the_undamaged_store_evaluates(tiny_store, store_pred):
    assert evaluate_store(tiny_store, store_pred) == 0


@pytest.mark.parametrize("case", {**STORE_DAMAGE, **SPLIT_DAMAGE}, ids=list({**STORE_DAMAGE, **SPLIT_DAMAGE}))
def test_damaged_store(case, tiny_store, store_pred, tmp_path, capsys):
    damage, words = {**STORE_DAMAGE, **SPLIT_DAMAGE}[case]
    store = copy_store(tiny_store, tmp_path / "store")
    path = damage(store / VERSION)
    assert evaluate_store(store, store_pred) == 2
    one_error_line(capsys, "evalkit", str(path), words)


def first_box(document: dict) -> dict:
    return next(boxes for boxes in document["results"].values() if boxes)[0]


def sample_listed_twice(text: str, document: dict) -> str:
    token = next(iter(document["results"]))
    return text.replace('"results": {', '"results": {' + json.dumps(token) + ": [], ", 1)


def change_box(change):
    def rewrite(text: str, document: dict) -> str:
        change(first_box(document))
        return json.dumps(document)
    return rewrite


# class -> (rewrite of the submission text (text, parsed document) -> text, words)
SUBMISSION_DAMAGE = {
    "missing": (None, "cannot read submission"),
    "empty": (lambda text, d: "", "not valid JSON"),
    "truncated": (lambda text, d: text[:len(text) // 2], "not valid JSON"),
    "non-finite": (change_box(lambda box: box.update(translation=[math.nan, 0.0, 0.0])), "field 'translation'"),
    "wrong type": (change_box(lambda box: box.update(detection_score="high")), "field 'detection_score'"),
    "wrong count": (change_box(lambda box: box.update(size=[1.0, 2.0])), "field 'size'"),
    "duplicate sample": (sample_listed_twice, "appears twice"),
    "dangling sample": (lambda text, d: json.dumps({**d, "results": {**d["results"], "stranger": []}}),
                        "not in the split: 'stranger'"),
    "encoding": (lambda text, d: text.replace('"meta": {', '"meta": {"\udcff": 1, ', 1), "utf-8"),
    "nested too deeply": (lambda text, d: "[" * 100_000 + "]" * 100_000, "nested too deeply"),
}


@pytest.mark.parametrize("case", SUBMISSION_DAMAGE, ids=list(SUBMISSION_DAMAGE))
def test_bad_submission(case, files, tmp_path, capsys):
    rewrite, words = SUBMISSION_DAMAGE[case]
    pred = tmp_path / "pred.json"
    if rewrite is not None:
        text = files["pred"].read_text()
        pred.write_bytes(rewrite(text, json.loads(text)).encode("utf-8", "surrogateescape"))
    out = tmp_path / "out"
    assert main(["evaluate", "--gt", str(files["gt"]), "--pred", str(pred), "--preset", PRESET, "--out",
                 str(out)]) == 2
    one_error_line(capsys, "evalkit", str(pred), words)
    assert not out.exists()


# class -> (configuration file bytes or None for a missing file, words)
CONFIGURATIONS = {
    "missing": (None, "cannot read configuration"),
    "empty": (b"", "not valid JSON"),
    "truncated": (b'{"dist_ths": [0.5, 1', "not valid JSON"),
    "non-finite": (b'{"dist_th_tp": NaN}', "field 'dist_th_tp': must be a finite number"),
    "wrong type": (b'{"dist_th_tp": "far"}', "field 'dist_th_tp'"),
    "not an object": (b"[1, 2]", "must be a JSON object"),
    "unknown key": (b'{"dist_tresholds": [1.0]}', "field 'dist_tresholds'"),
    "duplicate key": (b'{"dist_th_tp": 2.0, "dist_th_tp": 4.0}', "key 'dist_th_tp' appears twice"),
    "duplicate threshold": (b'{"dist_ths": [0.5, 1.0, 1.0, 2.0]}', "field 'dist_ths': a threshold listed twice"),
    "encoding": (b'{"dist_th_tp\xff": 2.0}', "utf-8"),
    "nested too deeply": (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
}


@pytest.mark.parametrize("case", CONFIGURATIONS, ids=list(CONFIGURATIONS))
def test_bad_configuration(case, files, tmp_path, capsys):
    content, words = CONFIGURATIONS[case]
    config = tmp_path / "config.json"
    if content is not None:
        config.write_bytes(content)
    assert main(["evaluate", "--gt", str(files["gt"]), "--pred", str(files["pred"]), "--preset", PRESET,
                 "--config", str(config)]) == 2
    one_error_line(capsys, "evalkit", str(config), words)


@pytest.mark.parametrize("option, words", [
    (["--range-bands", "0,nan,inf"], "--range-bands"), (["--range-bands", "40,20"], "--range-bands"),
    (["--range-bands", "0,far"], "--range-bands"), (["--sectors", "-1"], "--sectors"),
    (["--sectors", "100000"], "--sectors must be between 0 and 360"), (["--split", "val"], "predefined"),
], ids=["non-finite band", "decreasing bands", "band of wrong type", "negative sectors", "too many sectors",
        "predefined split"])
def test_bad_option(option, words, files, tiny_store, store_pred, capsys):
    gt, pred = (tiny_store, store_pred) if option[0] == "--split" else (files["gt"], files["pred"])
    assert main(["evaluate", "--gt", str(gt), "--pred", str(pred), "--preset", PRESET, *option]) == 2
    one_error_line(capsys, "evalkit", words)


@pytest.fixture
def earlier_output(files, tmp_path) -> tuple[list[str], Path, dict]:
    out = tmp_path / "out"
    argv = ["evaluate", "--gt", str(files["gt"]), "--pred", str(files["pred"]), "--preset", PRESET, "--sectors", "0",
            "--out", str(out)]
    assert main(argv) == 0
    return argv, out, tree_digest(out)


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC, errno.EACCES],
                         ids=["read-only", "full disk", "no permission"])
def test_unwritable_output_leaves_the_earlier_results(code, earlier_output, capsys, broken_disk):
    argv, out, before = earlier_output
    capsys.readouterr()
    broken_disk(out, code)
    assert main(argv) == 2
    one_error_line(capsys, "evalkit", str(out / "metrics_summary.json"), f"cannot write ({os.strerror(code)})")
    assert tree_digest(out) == before and sorted(p.name for p in out.iterdir()) == sorted(before)


def test_disk_full_at_the_second_file_leaves_the_earlier_pair(earlier_output, capsys, monkeypatch):
    """metrics_summary.json written, then the disk is full for metrics_details.json: neither is replaced."""
    argv, out, before = earlier_output
    capsys.readouterr()
    real_open = os.open

    def details_on_a_full_disk(path, flags, *args, **kwargs):
        if os.path.basename(path).startswith(".metrics_details.json."):
            return real_open("/dev/full", os.O_WRONLY)
        return real_open(path, flags, *args, **kwargs)
    monkeypatch.setattr(os, "open", details_on_a_full_disk)
    assert main(argv) == 2
    one_error_line(capsys, "evalkit", str(out / "metrics_details.json"), "cannot write")
    assert tree_digest(out) == before and sorted(p.name for p in out.iterdir()) == sorted(before)


def test_interrupted_write_leaves_the_earlier_results(earlier_output, capsys, monkeypatch):
    argv, out, before = earlier_output
    capsys.readouterr()

    def interrupted(*_args):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "replace", interrupted)
    assert main(argv) == 130
    assert capsys.readouterr().err.strip() == "evalkit: interrupted"
    assert tree_digest(out) == before and sorted(p.name for p in out.iterdir()) == sorted(before)


def test_output_that_is_a_file(files, tmp_path, capsys):
    out = tmp_path / "out"
    out.write_text("mine")
    assert main(["evaluate", "--gt", str(files["gt"]), "--pred", str(files["pred"]), "--preset", PRESET,
                 "--sectors", "0", "--out", str(out)]) == 2
    one_error_line(capsys, "evalkit", str(out), "cannot write")
    assert out.read_text() == "mine"


@pytest.mark.parametrize("case", ["submission listed twice", "name listed twice", "empty name", "name count"])
def test_bad_leaderboard_arguments(case, files, tmp_path, capsys):
    other = tmp_path / "other.json"
    other.write_text(files["pred"].read_text())
    submissions, names, words = [files["pred"], other], "A,B", ""
    if case == "submission listed twice":
        submissions, words = [files["pred"], files["pred"]], "submission listed twice"
    elif case == "name listed twice":
        names, words = "A,A", "'A' is listed twice"
    elif case == "empty name":
        names, words = "A,", "'' is empty"
    else:
        names, words = "A", "--names lists 1 names for 2 submissions"
    out = tmp_path / "board"
    assert main(["leaderboard", "--gt", str(files["gt"]), "--preset", PRESET, *map(str, submissions), "--names", names,
                 "--out", str(out)]) == 2
    one_error_line(capsys, "evalkit", words)
    assert not out.exists()


def test_leaderboard_of_a_bad_configuration(files, tmp_path, capsys):
    config = tmp_path / "config.json"
    config.write_bytes(CONFIGURATIONS["duplicate key"][0])
    out = tmp_path / "board"
    assert main(["leaderboard", "--gt", str(files["gt"]), "--preset", PRESET, "--config", str(config),
                 str(files["pred"]), "--out", str(out)]) == 2
    one_error_line(capsys, "evalkit", str(config), "appears twice")
    assert not out.exists()
