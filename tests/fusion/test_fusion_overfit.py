"""End to end through the CLI: a tiny GA-HF overfits a 4-frame store to car AP >= 0.9 (decode + eval package)."""
import csv
import json
import shutil

import pytest

from eval.api import evaluate
from fusion.cli import main
from fusion.configs import TRAINING
from fusion.training.checkpoint import load_checkpoint
from fusion_store import write_store
from test_fusion_image_crop import crop_store


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny GA-HF trained for 60 steps on a 4-frame store through ``fusionkit train``."""
    root = tmp_path_factory.mktemp("overfit")
    store = root / "store"
    write_store(store, scenes=(("toy_a", 4),), cars=2, seed=3)
    run = root / "run"
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--out", str(run), "--split", "toy_a", "--max-steps", "60", "--batch-size", "4", "--lr", "3e-3",
                 "--warmup-steps", "0", "--no-augment", "--precise-bn", "1", "--validate-every", "30",
                 "--val-split", "toy_a"]) == 0
    return root, store, run / "checkpoint.pt"


def test_tiny_ga_hf_overfits_four_frames_through_train_test_and_eval(trained):
    root, store, checkpoint = trained
    assert (checkpoint.parent / "losses.png").exists()
    with open(checkpoint.parent / "losses.csv") as handle:
        rows = list(csv.DictReader(handle))
    validated = [row for row in rows if row.get("val/mAP")]
    assert [int(row["step"]) for row in validated] == [30, 60]  # in-process validation through the eval package
    # (before the final precise-BN pass the running statistics are still far off, so no accuracy is asked here)
    assert all(0 <= float(row[key]) <= 1 for row in validated for key in ("val/mAP", "val/NDS", "val/NDS_3"))
    results = root / "results.json"
    assert main(["test", "--checkpoint", str(checkpoint), "--data", str(store), "--split", "toy_a",
                 "--out", str(results)]) == 0
    submission = json.loads(results.read_text())
    assert sorted(submission["results"]) == [f"toy_a-{k}" for k in range(4)]
    result = evaluate(str(store), submission, preset="kitti360", split="toy_a")
    assert result.mean_dist_aps["car"] >= 0.9
    assert result.label_tp_errors["car"]["trans_err"] < 0.5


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
