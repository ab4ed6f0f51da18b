"""Training throughput and peak GPU memory of GA-HF (C) at paper scale with AMP, against BEVFusion in the same run.

Synthetic frames at the full input size (2 fisheyes, KITTI-360 crop 704x256, ~110k LiDAR points, 20 boxes) so that
no store is needed. Prints samples/s, peak memory and the GA-HF / BEVFusion throughput ratio, and which sparse
backend ran the SECOND LiDAR encoder (spconv on CUDA when importable, else the pure-PyTorch sparse conv).

    python bench/train_full_gpu.py [--batch-size 4] [--steps 20] [--warmup 5]
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import torch


def synthetic_batch(config, batch_size: int, points: int, boxes: int, device):
    from fusion.batch import Batch

    g = torch.Generator().manual_seed(0)
    half = config.bev.half_range
    batch = Batch(tokens=[f"bench-{b}" for b in range(batch_size)])
    width, height = config.camera.input_size
    fw, fh = width // 16, height // 16
    # an ideal 190-degree equidistant fisheye per camera, looking left and right
    v, u = torch.meshgrid(torch.arange(fh) - (fh - 1) / 2, torch.arange(fw) - (fw - 1) / 2, indexing="ij")
    theta = torch.hypot(u, v) / (fw / math.radians(190))
    scale = torch.where(theta > 0, torch.sin(theta) / torch.hypot(u, v).clamp_min(1e-9), torch.zeros(()))
    rays = torch.stack([u * scale, v * scale, torch.cos(theta)], -1)
    transforms = []
    for side in (1.0, -1.0):
        transform = torch.eye(4)
        transform[:3, :3] = torch.tensor([[side, 0.0, 0.0], [0.0, 0.0, side], [0.0, -1.0, 0.0]]).T
        transform[:3, 3] = torch.tensor([0.2, 0.5 * side, 1.5])
        transforms.append(transform)
    batch.images = torch.rand(batch_size, 2, 3, height, width, generator=g)
    batch.rays = rays.expand(batch_size, 2, -1, -1, -1).clone()
    batch.ray_valid = torch.ones(batch_size, 2, fh, fw, dtype=torch.bool)
    batch.cam_to_ego = torch.stack(transforms).expand(batch_size, -1, -1, -1).clone()
    xyz = torch.rand(points * batch_size, 3, generator=g) * torch.tensor([2 * half, 2 * half, 6.0]) - \
        torch.tensor([half, half, 4.0])
    batch.points = torch.cat([xyz, torch.rand(len(xyz), 1, generator=g)], 1)
    batch.point_batch = torch.arange(batch_size).repeat_interleave(points)
    batch.boxes = [torch.cat([torch.rand(boxes, 2, generator=g) * 80 - 40, torch.full((boxes, 1), -1.0),
                              torch.tensor([[4.2, 1.8, 1.6]]).expand(boxes, -1),
                              torch.rand(boxes, 3, generator=g)], 1) for _ in range(batch_size)]
    batch.labels = [torch.zeros(boxes, dtype=torch.long) for _ in range(batch_size)]
    return batch.to(device)


def measure(name: str, args, device, size: str = "full") -> dict:
    """Median step time of ``name`` at ``size`` on ``device``; AMP and peak memory on CUDA only (the tests run a
    tiny size on the CPU)."""
    from fusion.configs import build_config
    from fusion.models.detector import Detector, count_parameters
    from fusion.models.lidar.sparse_voxel import SparseVoxelEncoder

    config = build_config(name, "kitti360", size)
    model = Detector(config).to(device).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.01, foreach=True)
    cuda = device.type == "cuda"
    scaler = torch.amp.GradScaler(device.type, enabled=cuda)
    batch = synthetic_batch(config, args.batch_size, args.points, 20, device)
    if cuda:
        torch.cuda.reset_peak_memory_stats(device)
    times = []
    for step in range(args.warmup + args.steps):
        if cuda:
            torch.cuda.synchronize(device)
        started = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.float16, enabled=cuda):
            losses = model(batch)
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(losses["total"]).backward()
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_(model.parameters(), 35.0)
        scaler.step(optimizer)
        scaler.update()
        if cuda:
            torch.cuda.synchronize(device)
        if step >= args.warmup:
            times.append(time.perf_counter() - started)
    seconds = sorted(times)[len(times) // 2]
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if cuda else math.nan
    lidar = model.lidar_encoder
    backend = lidar.backend_for(device) if isinstance(lidar, SparseVoxelEncoder) else "none (pillars)"
    return {"model": name, "parameters": count_parameters(model), "lidar": backend, "s/step": seconds,
            "samples/s": args.batch_size / seconds, "peak GiB": peak, "loss": float(losses["total"].detach())}


def arguments(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--points", type=int, default=110_000)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = arguments(argv)
    if not torch.cuda.is_available():
        print("train_full_gpu: error: needs a CUDA device (torch.cuda.is_available() is False); the CPU sizes are "
              "measured by bench/train_small.py", file=sys.stderr)
        return 2
    device = torch.device("cuda")
    print(f"device: {torch.cuda.get_device_name(device)}")
    rows = [measure(name, args, device) for name in ("ga_hf_c", "bevfusion")]
    for row in rows:
        print(f"{row['model']:>10}: {row['parameters'] / 1e6:.2f} M params, sparse backend {row['lidar']}, "
              f"{row['s/step']:.3f} s/step, "
              f"{row['samples/s']:.2f} samples/s, peak {row['peak GiB']:.2f} GiB, loss {row['loss']:.3f}")
    print(f"GA-HF / BEVFusion throughput: {rows[0]['samples/s'] / rows[1]['samples/s']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
