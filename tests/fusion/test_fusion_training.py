"""Training loop: schedule, checkpoints readable with weights_only, loss curves, and exact resume."""
import csv

import pytest
import torch

from fusion.batch import Sample, collate
from fusion.config import config_from_dict
from fusion.configs import build_config
from fusion.training.checkpoint import load_checkpoint
from fusion.training.loop import StepSampler, TrainOptions, FrameDataset, train
from fusion.training.schedule import lr_factor
from fusion_testing import synthetic_batch


class SyntheticFrames(FrameDataset):
    """Frames cut from a synthetic batch; the augmentation seed jitters the points (to prove it is replayed)."""

    def __init__(self, config, frames=4):
        self.batch = synthetic_batch(config, batch_size=frames, points=600)

    def __len__(self):
        return len(self.batch.tokens)

    def load(self, index, seed):
        b = self.batch
        jitter = torch.randn(1, 3, generator=torch.Generator().manual_seed(seed)) * 0.05
        points = b.points[b.point_batch == index].clone()
        points[:, :3] += jitter
        camera = {}
        if b.images is not None:
            camera = dict(images=b.images[index], rays=b.rays[index], ray_valid=b.ray_valid[index],
                          cam_to_ego=b.cam_to_ego[index])
        return Sample(b.tokens[index], points=points, boxes=b.boxes[index], labels=b.labels[index], **camera)


def test_lr_schedule_warmup_and_cosine():
    assert lr_factor(0, 100, 10) == pytest.approx(1 / 3)
    assert lr_factor(5, 100, 10) == pytest.approx(1 / 3 + 2 / 3 * 0.5)
    assert lr_factor(10, 100, 10) == pytest.approx(1.0)
    assert lr_factor(55, 100, 10) == pytest.approx(1e-3 + (1 - 1e-3) * 0.5)
    assert lr_factor(100, 100, 10) == pytest.approx(1e-3)


def test_step_sampler_is_a_function_of_the_step():
    full = list(StepSampler(5, 2, seed=3, start=0, stop=6))
    assert list(StepSampler(5, 2, seed=3, start=4, stop=6)) == full[4:]
    epoch0 = [i for batch in full[:2] for i, _ in batch]
    assert len(set(epoch0)) == 4  # no repeats inside an epoch, the odd frame dropped
    assert full[0] != full[2]  # a new permutation every epoch


def test_collate_concatenates_points_with_sample_index():
    config = build_config("centerpoint", "kitti360", "tiny")
    frames = SyntheticFrames(config)
    batch = collate([frames.load(0, 0), frames.load(1, 0)])
    assert batch.point_batch.tolist().count(1) == len(frames.load(1, 0).points)
    assert batch.batch_size == 2 and len(batch.boxes) == 2


@pytest.mark.parametrize("name", ["ga_hf_t"])  # dropout in the decoder: the RNG state must be restored too
def test_resume_equals_uninterrupted_run(tmp_path, name):
    config = build_config(name, "kitti360", "tiny")
    dataset = SyntheticFrames(config)
    options = TrainOptions(total_steps=5, batch_size=2, lr=1e-3, warmup_steps=2, checkpoint_every=100,
                           progress=False)
    straight = train(config, dataset, tmp_path / "straight", options)
    train(config, dataset, tmp_path / "resumed", TrainOptions(**{**options.__dict__, "stop_at": 3}))
    resumed = train(config, dataset, tmp_path / "resumed", options, resume=True)
    assert resumed["step"] == straight["step"] == 5
    assert [r["loss/total"] for r in resumed["history"]] == [r["loss/total"] for r in straight["history"]]
    for (key, a), b in zip(straight["model"].state_dict().items(), resumed["model"].state_dict().values()):
        assert torch.equal(a, b), key

    state = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")  # weights_only=True
    assert state["step"] == 5 and config_from_dict(state["config"]) == config
    with open(tmp_path / "resumed" / "losses.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5] and "loss/heatmap" in rows[0]
    assert (tmp_path / "resumed" / "losses.png").stat().st_size > 1000
    lrs = [r["lr"] for r in straight["history"]]
    assert lrs[1] > lrs[0] and lrs[-1] < lrs[2]  # warm-up then cosine


def test_training_reduces_the_loss(tmp_path):
    config = build_config("centerpoint", "kitti360", "tiny")
    result = train(config, SyntheticFrames(config), tmp_path, TrainOptions(total_steps=12, lr=3e-3, warmup_steps=0,
                                                                           progress=False))
    losses = [r["loss/total"] for r in result["history"]]
    assert sum(losses[-3:]) < sum(losses[:3])
