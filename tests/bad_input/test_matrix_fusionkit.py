"""``fusionkit train`` / ``test`` over the bad-input classes: the store, the split, the training options, the
checkpoint, the LiDAR files and the output. Each row: exit 2, one line naming the file or option, no traceback, no
training step (``train``) and no output written or the earlier one untouched.

Covered elsewhere (tests/fusion/test_fusion_bad_input.py): a dangling category, a sample_data without
calibrated_sensor_token, an annotation without ``next``, a corrupt or another config's checkpoint on ``--resume``,
a checkpoint whose config has a string section, pickled ``camera.weights``, and an unwritable ``train --out``
(read-only, full disk, no permission; found before the first step). A truncated camera image: test_fusion_overfit.
Not applicable: a YAML ``--config`` file's own classes belong to fusion/config.py (owned elsewhere; see the branch
report); ``params`` reads nothing but the config.
"""
from __future__ import annotations

import errno
import json
import os
import pickle
from pathlib import Path

import pytest
import torch
from matrix import SPLIT_DAMAGE, STORE_DAMAGE, VERSION, copy_store, exit_code, one_error_line

from fusion.cli import main
from fusion.configs import build_config
from fusion.models.detector import Detector

TRAIN = ["train", "--config", "centerpoint", "--dataset", "kitti360", "--size", "tiny", "--split", "kitti360_val",
         "--max-steps", "1", "--batch-size", "1", "--no-augment"]
NAN_FLOAT32 = b"\x00\x00\xc0\x7f"


@pytest.fixture
def no_training(monkeypatch):
    """Training must not start: the checks come first."""
    def refuse(*_args, **_kwargs):
        raise AssertionError("training started although the input is bad")
    monkeypatch.setattr("fusion.training.loop.train", refuse)


@pytest.mark.parametrize("case", {**STORE_DAMAGE, **SPLIT_DAMAGE}, ids=list({**STORE_DAMAGE, **SPLIT_DAMAGE}))
def test_damaged_store_stops_before_training(case, tiny_store, tmp_path, capsys, no_training):
    damage, words = {**STORE_DAMAGE, **SPLIT_DAMAGE}[case]
    store = copy_store(tiny_store, tmp_path / "store")
    path = damage(store / VERSION)
    assert main([*TRAIN, "--data", str(store), "--out", str(tmp_path / "run")]) == 2
    one_error_line(capsys, "fusionkit", str(path), words)
    assert not (tmp_path / "run").exists()


OPTIONS = {
    "zero steps": (["--max-steps", "0"], "--max-steps"),
    "zero batch": (["--batch-size", "0"], "--batch-size"),
    "zero epochs": (["--epochs", "0"], "--epochs"),
    "non-finite learning rate": (["--lr", "nan"], "--lr"),
    "negative learning rate": (["--lr=-1e-3"], "--lr"),
    "non-finite weight decay": (["--weight-decay", "nan"], "--weight-decay"),
    "infinite gradient clip": (["--grad-clip", "inf"], "--grad-clip"),
    "negative warm-up": (["--warmup-steps", "-1"], "--warmup-steps"),
    "zero checkpoint interval": (["--checkpoint-every", "0"], "--checkpoint-every"),
    "negative validation interval": (["--validate-every", "-1"], "--validate-every"),
    "negative precise-BN batches": (["--precise-bn", "-1"], "--precise-bn"),
    "non-finite image rotation": (["--image-rotation", "nan"], "--image-rotation"),
    "negative workers": (["--workers", "-1"], "--workers"),
    "non-finite lr factor": (["--lr-scale", "head=nan"], "factor of 'head'"),
    "lr factor of wrong type": (["--lr-scale", "head"], "PART=FACTOR"),
    "missing first stage": (["--init-from", "absent.pt"], "absent.pt: checkpoint not found"),
    "wrong type of value": (["--max-steps", "many"], "--max-steps"),
}


@pytest.mark.parametrize("case", OPTIONS, ids=list(OPTIONS))
def test_bad_training_option(case, tiny_store, tmp_path, capsys, no_training):
    option, words = OPTIONS[case]
    assert exit_code(main, [*TRAIN, "--data", str(tiny_store), "--out", str(tmp_path / "run"), *option]) == 2
    one_error_line(capsys, "fusionkit", words)
    assert not (tmp_path / "run").exists()


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """An untrained tiny CenterPoint checkpoint of the kitti360 config."""
    config = build_config("centerpoint", "kitti360", "tiny")
    path = tmp_path_factory.mktemp("checkpoint") / "checkpoint.pt"
    torch.save({"config": config.to_dict(), "model": Detector(config).state_dict()}, path)
    return path


def predict_argv(checkpoint: Path, store: Path, out: Path) -> list[str]:
    return ["test", "--checkpoint", str(checkpoint), "--data", str(store), "--split", "kitti360_val", "--out", str(out)]


CHECKPOINTS = {
    "missing": (None, "checkpoint not found"),
    "empty": (lambda data: b"", "not a readable checkpoint"),
    "truncated": (lambda data: data[: len(data) // 2], "not a readable checkpoint"),
    "pickled object": (lambda data: pickle.dumps({"config": os.system, "model": {}}, protocol=2), "not a readable checkpoint"),
    "wrong type": (lambda data: _saved([1, 2, 3]), "not a fusionkit checkpoint"),
}


def _saved(value) -> bytes:
    import io

    buffer = io.BytesIO()
    torch.save(value, buffer)
    return buffer.getvalue()


@pytest.mark.parametrize("case", CHECKPOINTS, ids=list(CHECKPOINTS))
def test_bad_checkpoint(case, checkpoint, tiny_store, tmp_path, capsys):
    change, words = CHECKPOINTS[case]
    bad = tmp_path / "bad.pt"
    if change is not None:
        bad.write_bytes(change(checkpoint.read_bytes()))
    out = tmp_path / "results.json"
    assert main(predict_argv(bad, tiny_store, out)) == 2
    one_error_line(capsys, "fusionkit", str(bad), words)
    assert not out.exists()


SCANS = {
    "empty scan": (lambda data: b"", "not a whole, non-zero number of 5-float points"),
    "truncated scan": (lambda data: data[:-8], "not a whole, non-zero number of 5-float points"),
    "non-finite scan": (lambda data: NAN_FLOAT32 * 5 + data[20:], "non-finite"),
}


@pytest.mark.parametrize("case", list(SCANS) + ["missing scan"])
def test_bad_lidar_file(case, checkpoint, tiny_store, tmp_path, capsys):
    store = copy_store(tiny_store, tmp_path / "store")
    scans = sorted((store / "samples" / "LIDAR_TOP").iterdir())
    for scan in scans:      # every scan, so that the val split's own is damaged
        if case == "missing scan":
            scan.unlink()
        else:
            scan.write_bytes(SCANS[case][0](scan.read_bytes()))
    out = tmp_path / "results.json"
    assert main(predict_argv(checkpoint, store, out)) == 2
    one_error_line(capsys, "fusionkit", "LIDAR_TOP", "missing" if case == "missing scan" else SCANS[case][1])
    assert not out.exists()


@pytest.fixture
def earlier_results(checkpoint, tiny_store, tmp_path) -> tuple[list[str], Path, bytes]:
    out = tmp_path / "out" / "results.json"
    out.parent.mkdir()
    out.write_text('{"earlier": true}')
    return predict_argv(checkpoint, tiny_store, out), out, out.read_bytes()


@pytest.mark.parametrize("code", [errno.EROFS, errno.ENOSPC], ids=["read-only", "full disk"])
def test_unwritable_results_leave_the_earlier_file(code, earlier_results, capsys, broken_disk):
    argv, out, before = earlier_results
    broken_disk(out.parent, code)
    assert main(argv) == 2
    one_error_line(capsys, "fusionkit", str(out), f"cannot write ({os.strerror(code)})")
    assert out.read_bytes() == before and [p.name for p in out.parent.iterdir()] == ["results.json"]


def test_interrupted_results_leave_the_earlier_file(earlier_results, capsys, monkeypatch):
    argv, out, before = earlier_results

    def interrupted(*_args):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "replace", interrupted)
    assert main(argv) == 130
    assert capsys.readouterr().err.strip().endswith("fusionkit: interrupted")
    assert out.read_bytes() == before and [p.name for p in out.parent.iterdir()] == ["results.json"]


def test_results_into_a_folder(checkpoint, tiny_store, tmp_path, capsys):
    out = tmp_path / "results.json"
    out.mkdir()
    assert main(predict_argv(checkpoint, tiny_store, out)) == 2
    one_error_line(capsys, "fusionkit", str(out), "cannot write")


@pytest.mark.parametrize("option, words", [
    (["--depth-loss-weight", "nan"], "--depth-loss-weight: expected a finite weight >= 0"),
    (["--camera-only-loss-weight=-1"], "--camera-only-loss-weight: expected a finite weight >= 0"),
    (["--frustum-z", "2", "1"], "field 'camera.frustum_z'"),
], ids=["non-finite depth weight", "negative camera-only weight", "inverted frustum"])
def test_bad_camera_option(option, words, tiny_store, tmp_path, capsys, no_training):
    argv = [*TRAIN, "--data", str(tiny_store), "--out", str(tmp_path / "run"), *option]
    argv[argv.index("centerpoint")] = "da_bevdet"
    assert main(argv) == 2
    one_error_line(capsys, "fusionkit", words)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("option, words", [(["--batch-size", "0"], "--batch-size"), (["--workers", "-1"], "--workers")])
def test_bad_test_option(option, words, checkpoint, tiny_store, tmp_path, capsys):
    out = tmp_path / "results.json"
    assert main([*predict_argv(checkpoint, tiny_store, out), *option]) == 2
    one_error_line(capsys, "fusionkit", words)
    assert not out.exists()


@pytest.mark.parametrize("case", ["non-finite score", "output is a folder", "unknown image format"])
def test_bad_show_arguments(case, checkpoint, tiny_store, tmp_path, capsys):
    token = json.loads((tiny_store / VERSION / "sample.json").read_text())[0]["token"]
    out, extra, words = tmp_path / "view.png", [], [str(tmp_path / "view.png"), "cannot write (Is a directory)"]
    if case == "non-finite score":
        extra, words = ["--score", "nan"], ["--score"]
    elif case == "output is a folder":
        out.mkdir()
    else:
        out, words = tmp_path / "view.txt", [str(tmp_path / "view.txt"), "unknown image format"]
    assert main(["show", "--checkpoint", str(checkpoint), "--data", str(tiny_store), "--sample", token, "--out",
                 str(out), *extra]) == 2
    one_error_line(capsys, "fusionkit", *words)
    assert not out.is_file()


CONFIG_FILE_ROWS = [
    ("non-finite", "config: ga_hf_c\ndataset: kitti360\nsize: tiny\nlidar:\n  pillar_channels: [.nan]\n",
     "field 'lidar.pillar_channels': expected finite numbers"),
    ("non-finite", "config: ga_hf_c\ndataset: kitti360\nsize: tiny\ncamera:\n  depth_loss_weight: .inf\n",
     "field 'camera.depth_loss_weight' must be a finite number"),
    ("wrong count", "config: ga_hf_c\ndataset: kitti360\nsize: tiny\ncamera:\n  camera_only_loss_weight: -1\n",
     "field 'camera.camera_only_loss_weight' must be >= 0"),
    ("duplicate", "config: ga_hf_c\nconfig: centerpoint\ndataset: kitti360\nsize: tiny\n", "found key 'config' twice"),
    ("encoding", b"\xff\xfe", "not UTF-8 text"),
    ("nesting", "config: ga_hf_c\ndataset: kitti360\nsize: tiny\nx: " + "[" * 5000 + "]" * 5000 + "\n",
     "nested too deeply"),
]


@pytest.mark.parametrize("kind,content,expected", CONFIG_FILE_ROWS, ids=[f"{r[0]}-{i}" for i, r in
                                                                         enumerate(CONFIG_FILE_ROWS)])
def test_config_file_rows(kind, content, expected, tmp_path, capsys):
    path = tmp_path / "config.yaml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    assert main(["params", "--config", str(path)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and str(path) in message and expected in message, message
    assert "Traceback" not in message
