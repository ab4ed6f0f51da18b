"""Two CPU processes with the gloo backend train through DistributedDataParallel and stay in sync; ``fusionkit
train`` under torchrun's environment reports from rank 0 only; ``--sync-bn`` on the CPU is a user error."""
import io
import os
import socket
from contextlib import redirect_stdout
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from fusion.cli import main
from fusion.configs import build_config
from fusion.training.loop import TrainOptions, train
from fusion_store import write_store
from test_fusion_training import SyntheticFrames

TINY_CLI = ["train", "--config", "centerpoint", "--dataset", "kitti360", "--size", "tiny", "--split", "toy_a",
            "--max-steps", "2", "--batch-size", "1", "--precise-bn", "0"]


def _worker(rank, world_size, store, out_dir, data, port):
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
    # what torchrun sets: the CLI joins the group itself (env://)
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world_size), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    printed = io.StringIO()
    with redirect_stdout(printed):
        code = main([*TINY_CLI, "--data", data, "--out", f"{out_dir}/cli"])
    Path(f"{out_dir}/cli_rank{rank}.txt").write_text(f"{code}\n{printed.getvalue()}")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_two_process_gloo_ddp(tmp_path):
    write_store(tmp_path / "data")
    mp.spawn(_worker, args=(2, str(tmp_path / "store"), str(tmp_path), str(tmp_path / "data"), _free_port()),
             nprocs=2, join=True)
    for rank in (0, 1):
        assert "SyncBatchNorm runs on CUDA devices only" in (tmp_path / f"sync_bn_rank{rank}.txt").read_text()
    assert not (tmp_path / "sync").exists()
    reports = [(tmp_path / f"cli_rank{rank}.txt").read_text().splitlines() for rank in (0, 1)]
    assert reports[0][0] == reports[1][0] == "0"
    assert len(reports[0]) == 2 and reports[0][1].startswith("step 2/2") and len(reports[1]) == 1  # rank 0 only
    assert torch.load(tmp_path / "cli" / "checkpoint.pt", weights_only=True)["step"] == 2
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


def test_sync_bn_on_the_cpu_is_a_user_error(tmp_path, capsys):
    write_store(tmp_path / "data", scenes=(("toy_a", 2),))
    assert main([*TINY_CLI, "--data", str(tmp_path / "data"), "--out", str(tmp_path / "run"), "--sync-bn"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and error.startswith("fusionkit: error: --sync-bn:") and "CUDA" in error
    assert not (tmp_path / "run").exists()
