"""``fusion.train`` / ``fusion.predict``: the same run and submission as ``fusionkit train`` / ``test``, metrics equal
to evalkit's on the written file, and bad input raised as the commands' one-line error."""
import json

import pytest
import torch

import eval as evaluation
import fusion
from calibkit.cli_support import UserError
from fusion.cli import main
from fusion_store import write_store


@pytest.fixture(scope="module")
def api_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("api")
    store = root / "store"
    write_store(store, scenes=(("toy_a", 4),), cars=2, seed=3)
    config = fusion.detector_config("ga_hf_c", dataset="kitti360", size="tiny", depth_loss_weight=1.0)
    run = fusion.train(config, store, root / "api", split="toy_a", max_steps=2, batch_size=2, augment=False,
                       precise_bn=0, progress=False)
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--split", "toy_a", "--max-steps", "2", "--batch-size", "2", "--no-augment", "--precise-bn", "0",
                 "--depth-loss-weight", "1.0", "--out", str(root / "cli")]) == 0
    return root, store, run


def test_train_returns_the_run_the_command_writes(api_run):
    root, _, run = api_run
    assert run.step == run.total_steps == 2 and run.checkpoint == root / "api" / "checkpoint.pt"
    assert run.config.camera.depth_loss_weight == 1.0 and not run.model.training
    ours = torch.load(run.checkpoint, weights_only=True)["model"]
    theirs = torch.load(root / "cli" / "checkpoint.pt", weights_only=True)["model"]
    assert ours.keys() == theirs.keys()
    for name in ours:
        torch.testing.assert_close(ours[name], theirs[name], msg=name)
    for name, tensor in run.model.state_dict().items():
        torch.testing.assert_close(tensor, ours[name], msg=name)


def test_predict_matches_the_command_and_evalkit(api_run):
    root, store, run = api_run
    predictions = fusion.predict(run.checkpoint, store, "toy_a", out=root / "api.json", evaluate=True, progress=False)
    assert main(["test", "--checkpoint", str(root / "cli" / "checkpoint.pt"), "--data", str(store), "--split",
                 "toy_a", "--out", str(root / "cli.json")]) == 0
    written = json.loads((root / "api.json").read_text())
    assert written == predictions.submission == json.loads((root / "cli.json").read_text())
    reference = evaluation.evaluate(evaluation.load_ground_truth(store, evaluation.preset("kitti360"), "toy_a"),
                                    root / "api.json", preset="kitti360")
    assert predictions.metrics["NDS"] == pytest.approx(reference.nd_score)
    assert predictions.metrics["mAP"] == pytest.approx(reference.mean_ap)
    assert {"camera_contribution/NDS", "lidar_contribution/NDS"} <= set(predictions.metrics)
    assert 0.0 <= predictions.diagnostics["depth_entropy"] <= 1.0


def test_bad_input_raises_the_commands_one_line_error(api_run, tmp_path):
    _, store, run = api_run
    with pytest.raises(UserError, match="--config ga_hf_c needs --dataset and --size"):
        fusion.detector_config("ga_hf_c")
    with pytest.raises(UserError, match="no camera stream"):
        fusion.detector_config("centerpoint", dataset="kitti360", size="tiny", depth_loss_weight=1.0)
    with pytest.raises(UserError, match="checkpoint not found"):
        fusion.predict(tmp_path / "missing.pt", store, "toy_a")
    with pytest.raises(UserError, match="--ablate lidar: config dap_bevdet has no lidar stream"):
        camera_only = fusion.train(fusion.detector_config("dap_bevdet", dataset="kitti360", size="tiny"), store,
                                   tmp_path / "dap", split="toy_a", max_steps=1, precise_bn=0, progress=False)
        fusion.predict(camera_only.checkpoint, store, "toy_a", ablate="lidar")
