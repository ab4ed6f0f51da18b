"""End to end through the CLIs: a tiny GA-HF overfits 4 frames of a simulated KITTI-360 replica to car AP >= 0.9.

The replica is written by the simulator (``convertkit synth kitti360``) and converted by the real converter
(``convertkit kitti360``); training and inference go through ``fusionkit train`` / ``fusionkit test`` (decode
included) and the score through the eval package. The toy store of ``fusion_store`` serves the figure and
user-error tests below, which need its known tokens, image sizes and box counts.
"""
import csv
import json
import shutil

import pytest

from converters.cli import main as convertkit
from eval.api import evaluate, resolve_config
from fusion.cli import main
from fusion.configs import TRAINING
from fusion.training.checkpoint import load_checkpoint
from fusion_store import write_store
from test_fusion_image_crop import crop_store

# 8 frames make two annotation windows, so kitti360_train holds frames 0-3; seed 2 puts 18 cars (4-5 a frame)
# within 12 m of the ego in them (of 49 within the preset's 50 m), where the tiny grid sees them
REPLICA = ["--frames", "8", "--seed", "2", "--scale", "0.25"]
TRAIN_SPLIT = "kitti360_train"
TINY_CAR_RANGE = 12.0  # m: the tiny grid spans +-12.8 m (51.2 / 4); the preset's 50 m car range is the full grid's


@pytest.fixture(scope="module")
def replica_trained(tmp_path_factory):
    """A tiny GA-HF trained for 60 steps on the 4 training frames of a converted replica, via ``fusionkit train``."""
    root = tmp_path_factory.mktemp("overfit-replica")
    assert convertkit(["synth", "kitti360", str(root / "replica"), *REPLICA, "--quiet"]) == 0
    store = root / "store"
    assert convertkit(["kitti360", str(root / "replica"), str(store), "--quiet"]) == 0
    run = root / "run"
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--out", str(run), "--split", TRAIN_SPLIT, "--max-steps", "60", "--batch-size", "4", "--lr", "3e-3",
                 "--warmup-steps", "0", "--no-augment", "--precise-bn", "1", "--validate-every", "30",
                 "--val-split", TRAIN_SPLIT]) == 0
    return root, store, run / "checkpoint.pt"


def test_tiny_ga_hf_overfits_four_replica_frames_through_train_test_and_eval(replica_trained):
    """Car AP >= 0.9 on the 4 frames it was trained on, through ``fusionkit test`` and ``eval.evaluate``.

    The ``tiny`` BEV grid covers only +-12.8 m while the replica's cars lie 4-50 m out, so the kitti360 preset is
    evaluated with its car ``class_range`` overridden to 12 m (the eval package's config override); every other
    setting is the preset's. At the preset's 50 m most cars lie outside the grid and the AP stays far lower.
    """
    root, store, checkpoint = replica_trained
    assert (checkpoint.parent / "losses.png").exists()
    with open(checkpoint.parent / "losses.csv") as handle:
        rows = list(csv.DictReader(handle))
    validated = [row for row in rows if row.get("val/mAP")]
    assert [int(row["step"]) for row in validated] == [30, 60]  # in-process validation through the eval package
    # (before the final precise-BN pass the running statistics are still far off, so no accuracy is asked here)
    assert all(0 <= float(row[key]) <= 1 for row in validated for key in ("val/mAP", "val/NDS", "val/NDS_3"))
    tables = store / "v1.0-kitti360"
    (scene_name,) = json.loads((tables / "splits.json").read_text())[TRAIN_SPLIT]  # one annotation window
    (scene,) = [s for s in json.loads((tables / "scene.json").read_text()) if s["name"] == scene_name]
    tokens = sorted(s["token"] for s in json.loads((tables / "sample.json").read_text())
                    if s["scene_token"] == scene["token"])
    results = root / "results.json"
    assert main(["test", "--checkpoint", str(checkpoint), "--data", str(store), "--split", TRAIN_SPLIT,
                 "--out", str(results)]) == 0
    submission = json.loads(results.read_text())
    assert len(tokens) == 4 and sorted(submission["results"]) == tokens
    ranges = dict(resolve_config("kitti360").class_range, car=TINY_CAR_RANGE)
    result = evaluate(str(store), submission, preset="kitti360", config={"class_range": ranges}, split=TRAIN_SPLIT)
    assert result.counts()["gt"]["car"] >= 4  # enough cars inside the grid for the AP to mean something
    assert result.mean_dist_aps["car"] >= 0.9
    assert result.label_tp_errors["car"]["trans_err"] < 0.5
    full_range = evaluate(str(store), submission, preset="kitti360", split=TRAIN_SPLIT)
    assert full_range.counts()["gt"]["car"] > 2 * result.counts()["gt"]["car"]
    assert full_range.mean_dist_aps["car"] < 0.6  # 0.42 when written: the cars beyond the grid are never found


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny GA-HF trained for 5 steps on a 4-frame toy store, for the figure and user-error tests."""
    root = tmp_path_factory.mktemp("overfit")
    store = root / "store"
    write_store(store, scenes=(("toy_a", 4),), cars=2, seed=3)
    run = root / "run"
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--out", str(run), "--split", "toy_a", "--max-steps", "5", "--batch-size", "4", "--lr", "3e-3",
                 "--warmup-steps", "0", "--no-augment", "--precise-bn", "1"]) == 0
    return root, store, run / "checkpoint.pt"


def test_attention_and_show_figures(trained, capsys):
    root, store, checkpoint = trained
    figure = root / "attention.png"
    assert main(["attention", "--checkpoint", str(checkpoint), "--data", str(store), "--split", "toy_a",
                 "--samples", "3", "--out", str(figure)]) == 0
    assert figure.stat().st_size > 5000 and "over 3 samples" in capsys.readouterr().out
    scene = root / "show.png"
    assert main(["show", "--checkpoint", str(checkpoint), "--data", str(store), "--sample", "toy_a-1",
                 "--out", str(scene)]) == 0
    assert scene.stat().st_size > 20000 and "2 ground-truth boxes" in capsys.readouterr().out
    assert main(["show", "--checkpoint", str(checkpoint), "--data", str(store), "--sample", "nope",
                 "--out", str(scene)]) == 2
    assert "no sample with token 'nope'" in capsys.readouterr().err


def test_show_puts_pre_cropped_images_back_in_the_source_frame(trained, tmp_path, capsys):
    _, store, checkpoint = trained
    cropped = tmp_path / "cropped"
    shutil.copytree(store, cropped)
    crop_store(cropped, (60, 180, 560, 320))
    scene = tmp_path / "show.png"
    assert main(["show", "--checkpoint", str(checkpoint), "--data", str(cropped), "--sample", "toy_a-1",
                 "--out", str(scene)]) == 0
    assert scene.stat().st_size > 20000 and "2 ground-truth boxes" in capsys.readouterr().out


@pytest.mark.parametrize("argv,message", [
    (["test", "--checkpoint", "/no/such.pt", "--data", "/tmp", "--split", "x", "--out", "/tmp/r.json"],
     "checkpoint not found"),
    (["train", "--config", "centerpoint", "--dataset", "kitti360", "--size", "tiny", "--data", "/no/store",
      "--out", "/tmp/run"], "store directory not found"),
])
def test_cli_user_errors(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_unknown_split_names_the_file_and_field(tmp_path, capsys):
    write_store(tmp_path, scenes=(("toy_a", 2),))
    assert main(["train", "--config", "centerpoint", "--dataset", "kitti360", "--size", "tiny", "--data",
                 str(tmp_path), "--out", str(tmp_path / "run"), "--split", "toy_z"]) == 2
    err = capsys.readouterr().err
    assert "splits.json" in err and "'toy_z'" in err


def test_batch_larger_than_the_split_is_a_user_error(tmp_path, capsys):
    write_store(tmp_path, scenes=(("toy_a", 2),))
    assert main(["train", "--config", "centerpoint", "--dataset", "kitti360", "--size", "tiny", "--data",
                 str(tmp_path), "--out", str(tmp_path / "run"), "--split", "toy_a", "--batch-size", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("fusionkit: error: --batch-size:") and "2 frames" in err


def test_missing_image_during_test_is_a_user_error(tmp_path, capsys, trained):
    _, store, checkpoint = trained
    broken = tmp_path / "store"
    shutil.copytree(store, broken)
    (broken / "samples" / "CAM_LEFT" / "toy_a-2.jpg").unlink()
    assert main(["test", "--checkpoint", str(checkpoint), "--data", str(broken), "--split", "toy_a",
                 "--out", str(tmp_path / "r.json")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("fusionkit:")]
    assert len(errors) == 1 and "toy_a-2.jpg" in errors[0] and "unreadable" in errors[0]  # no traceback


def test_train_defaults_come_from_the_size_recipe(tmp_path):
    write_store(tmp_path / "store", scenes=(("toy_a", 2),))
    common = ["train", "--config", "centerpoint", "--dataset", "kitti360", "--size", "tiny", "--data",
              str(tmp_path / "store"), "--split", "toy_a", "--max-steps", "1", "--no-augment"]
    assert main([*common, "--out", str(tmp_path / "recipe")]) == 0
    assert main([*common, "--out", str(tmp_path / "given"), "--lr", "5e-4", "--warmup-steps", "3",
                 "--precise-bn", "0"]) == 0
    recipe = load_checkpoint(tmp_path / "recipe" / "checkpoint.pt")["options"]
    given = load_checkpoint(tmp_path / "given" / "checkpoint.pt")["options"]
    keys = ("lr", "warmup_steps", "precise_bn_batches")
    assert [recipe[k] for k in keys] == [TRAINING["tiny"][k] for k in keys]
    assert [given[k] for k in keys] == [5e-4, 3, 0]
    assert TRAINING["full"]["lr"] == 1e-4  # the paper's rate at paper scale
