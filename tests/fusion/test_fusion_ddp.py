"""Two CPU processes with the gloo backend train through DistributedDataParallel and stay in sync."""
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from fusion.configs import build_config
from fusion.training.loop import TrainOptions, train
from test_fusion_training import SyntheticFrames


def _worker(rank, world_size, store, out_dir):
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=world_size)
    try:
        config = build_config("centerpoint", "kitti360", "tiny")
        result = train(config, SyntheticFrames(config, frames=4), out_dir,
                       TrainOptions(total_steps=3, batch_size=1, lr=1e-3, warmup_steps=0, progress=False))
        torch.save({k: v.clone() for k, v in result["model"].state_dict().items()}, f"{out_dir}/rank{rank}.pt")
        try:  # SyncBatchNorm has no CPU kernel: asking for it under gloo fails before any step, on every rank
            train(config, SyntheticFrames(config, frames=4), f"{out_dir}/sync", TrainOptions(
                total_steps=1, batch_size=1, warmup_steps=0, progress=False, sync_bn=True))
        except ValueError as error:
            Path(f"{out_dir}/sync_bn_rank{rank}.txt").write_text(str(error))
    finally:
        dist.destroy_process_group()


def test_two_process_gloo_ddp(tmp_path):
    mp.spawn(_worker, args=(2, str(tmp_path / "store"), str(tmp_path)), nprocs=2, join=True)
    for rank in (0, 1):
        assert "SyncBatchNorm runs on CUDA devices only" in (tmp_path / f"sync_bn_rank{rank}.txt").read_text()
    assert not (tmp_path / "sync").exists()
    first = torch.load(tmp_path / "rank0.pt", weights_only=True)
    second = torch.load(tmp_path / "rank1.pt", weights_only=True)
    start = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert start["step"] == 3  # written once, by rank 0
    for key in first:
        if "running" in key or "num_batches" in key:
            continue  # BN statistics are per process (no SyncBatchNorm)
        assert torch.equal(first[key], second[key]), key  # averaged gradients keep the replicas identical
    running = [k for k in first if "running_mean" in k]
    assert any(not torch.equal(first[k], second[k]) for k in running)  # each rank saw different frames
    torch.manual_seed(0)
    from fusion.models.detector import Detector

    initial = Detector(build_config("centerpoint", "kitti360", "tiny")).state_dict()
    assert any(not torch.equal(first[k], initial[k]) for k in first if "weight" in k)  # and it trained
