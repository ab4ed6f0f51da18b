"""bench/train_full_gpu.py without a GPU: a one-line exit 2; its synthetic batch and AdamW training step checked on
the CPU at the tiny size (the full size's forward alone takes ~40 s on one core, too slow for a unit test)."""
import importlib
import math

import pytest
import torch

from fusion.configs import build_config
from fusion.models.detector import Detector, count_parameters

bench = importlib.import_module("bench.train_full_gpu")


def test_without_cuda_it_is_one_line_and_exit_2(monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert bench.main([]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("train_full_gpu: error: needs a CUDA device")


def test_synthetic_batch_has_the_full_configs_shapes():
    config = build_config("ga_hf_c", "kitti360", "full")
    batch = bench.synthetic_batch(config, 2, 1000, 20, torch.device("cpu"))
    assert batch.images.shape == (2, 2, 3, 256, 704) and batch.rays.shape == (2, 2, 16, 44, 3)
    torch.testing.assert_close(batch.rays.norm(dim=-1), torch.ones(2, 2, 16, 44))
    assert batch.points.shape == (2000, 4) and torch.equal(batch.point_batch.bincount(), torch.tensor([1000, 1000]))
    assert all(box.shape == (20, 9) and box[:, :2].abs().max() < config.bev.half_range for box in batch.boxes)


@pytest.mark.parametrize("name", ["ga_hf_c", "bevfusion"])
def test_training_step_runs_on_the_cpu_at_tiny_size(name):
    args = bench.arguments(["--batch-size", "1", "--steps", "2", "--warmup", "0", "--points", "2000"])
    torch.manual_seed(0)
    row = bench.measure(name, args, torch.device("cpu"), size="tiny")
    assert row["model"] == name and math.isfinite(row["loss"]) and row["s/step"] > 0 and math.isnan(row["peak GiB"])
    assert row["parameters"] == count_parameters(Detector(build_config(name, "kitti360", "tiny")))
