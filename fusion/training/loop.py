"""The training loop: AdamW, warm-up + cosine, gradient clipping, AMP on CUDA, checkpoints with exact resume.

Data order is a function of the step alone: epoch ``e`` visits ``randperm(len(dataset))`` drawn from a generator
seeded with ``seed + e``, in consecutive batches (last partial batch dropped), and every sample gets its own
augmentation seed. Resuming from a checkpoint therefore replays exactly the batches an uninterrupted run would see.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm import tqdm

from fusion.batch import collate
from fusion.config import DetectorConfig
from fusion.models.detector import Detector
from fusion.training.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from fusion.training.curves import write_csv, write_png
from fusion.training.init_from import load_matching
from fusion.training.schedule import lr_factor

CHECKPOINT = "checkpoint.pt"


@dataclass(frozen=True)
class TrainOptions:
    """``total_steps`` is the schedule length; ``stop_at`` ends this invocation early (an interruption);
    ``precise_bn_batches`` re-estimates the BN statistics over that many training batches once the schedule ends;
    ``sync_bn`` makes BatchNorm use the statistics of all ranks under DistributedDataParallel (CUDA only);
    ``lr_scale`` multiplies the learning rate of named parts of the detector (``(("image_backbone", 0.1), ...)``,
    names from :data:`BRANCHES`); ``init_from`` is a checkpoint whose matching tensors start a fresh run
    (:mod:`fusion.training.init_from`), ``freeze_loaded`` keeps those tensors fixed."""

    total_steps: int
    batch_size: int = 2
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup_steps: int = 500
    grad_clip: float = 35.0
    checkpoint_every: int = 100
    validate_every: int = 0
    seed: int = 0
    workers: int = 0
    device: str = "cpu"
    stop_at: int | None = None
    precise_bn_batches: int = 0
    sync_bn: bool = False
    progress: bool = True
    lr_scale: tuple[tuple[str, float], ...] = ()
    init_from: str | None = None
    freeze_loaded: bool = False


class FrameDataset(Dataset):
    """What the trainer needs from a dataset: ``len`` and ``load(index, seed) -> fusion.batch.Sample``."""

    def __len__(self) -> int:
        raise NotImplementedError

    def load(self, index: int, seed: int):
        raise NotImplementedError

    def __getitem__(self, item: tuple[int, int]):
        index, seed = item
        return self.load(index, seed)


class StepSampler(Sampler):
    """Batches of ``(index, augmentation seed)`` for steps ``start, start + 1, ...`` (see the module docstring);
    with several processes, rank ``r`` takes the ``r``-th of ``world_size`` consecutive batches of each step."""

    def __init__(self, size: int, batch_size: int, seed: int, start: int, stop: int, rank: int = 0,
                 world_size: int = 1):
        if size < batch_size * world_size:
            raise ValueError(f"dataset of {size} frames is smaller than one batch of {batch_size} x {world_size}")
        self.size, self.batch_size, self.seed, self.start, self.stop = size, batch_size, seed, start, stop
        self.rank, self.world_size = rank, world_size
        self.steps_per_epoch = size // (batch_size * world_size)

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def __iter__(self):
        permutation, epoch = None, -1
        for step in range(self.start, self.stop):
            if step // self.steps_per_epoch != epoch:
                epoch = step // self.steps_per_epoch
                permutation = torch.randperm(self.size, generator=torch.Generator().manual_seed(self.seed + epoch))
            offset = ((step % self.steps_per_epoch) * self.world_size + self.rank) * self.batch_size
            indices = permutation[offset: offset + self.batch_size].tolist()
            yield [(index, ((self.seed * 1_000_003 + epoch) * 1_000_003 + index) % 2**31) for index in indices]


# the detector's parts that get their own parameter group, gradient norm and learning-rate factor
BRANCHES = ("image_backbone", "view_transform", "lidar_encoder", "fuser", "decoder", "neck", "head")


def check_lr_scale(lr_scale: tuple[tuple[str, float], ...]) -> None:
    """Raise ValueError for a part not in :data:`BRANCHES` or a factor that is negative or not finite."""
    for name, factor in lr_scale:
        if name not in BRANCHES:
            raise ValueError(f"lr_scale: unknown part {name!r}; choose from {', '.join(BRANCHES)}")
        if not (math.isfinite(factor) and factor >= 0):
            raise ValueError(f"lr_scale: factor of {name!r} must be a finite number >= 0, got {factor!r}")


def parameter_groups(model: torch.nn.Module, options: TrainOptions) -> list[dict]:
    """One AdamW group per part of :data:`BRANCHES` that has trainable parameters, ``lr`` scaled by
    ``options.lr_scale``; each group is named (``"name"``)."""
    check_lr_scale(options.lr_scale)
    scale = dict(options.lr_scale)
    groups = []
    for name in BRANCHES:
        part = getattr(model, name, None)
        params = [p for p in part.parameters() if p.requires_grad] if part is not None else []
        if params:
            groups.append({"name": name, "params": params, "lr": options.lr * scale.get(name, 1.0)})
    grouped = {id(p) for group in groups for p in group["params"]}
    rest = [p for p in model.parameters() if p.requires_grad and id(p) not in grouped]
    if rest:
        groups.append({"name": "other", "params": rest, "lr": options.lr})
    return groups


def branch_grad_norms(model: torch.nn.Module) -> dict[str, float]:
    """L2 norm of the (unscaled) gradients of each part of :data:`BRANCHES`, as ``{"grad/<part>": norm}``."""
    norms = {}
    for name in BRANCHES:
        part = getattr(model, name, None)
        grads = [p.grad for p in part.parameters() if p.grad is not None] if part is not None else []
        if grads:
            norms[f"grad/{name}"] = float(torch.linalg.vector_norm(torch.stack(
                [torch.linalg.vector_norm(g.float()) for g in grads])))
    return norms


def build_optimizer(model: torch.nn.Module, options: TrainOptions):
    optimizer = torch.optim.AdamW(parameter_groups(model, options), lr=options.lr,
                                  weight_decay=options.weight_decay, foreach=True)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: schedule_factor(step, options))
    return optimizer, scheduler


def schedule_factor(step: int, options: TrainOptions) -> float:
    """Learning-rate factor at optimiser step ``step`` (warm-up, then cosine)."""
    return lr_factor(step, options.total_steps, min(options.warmup_steps, options.total_steps))


def train(config: DetectorConfig, dataset: FrameDataset, out_dir: str | Path, options: TrainOptions,
          resume: bool = False, validate: Callable[[Detector, int], dict[str, float]] | None = None) -> dict:
    """Train ``config`` on ``dataset`` into ``out_dir`` (checkpoint.pt, losses.csv, losses.png).

    Under ``torchrun`` (an initialised process group) the model is wrapped in DistributedDataParallel, every rank
    reads its own share of each step's frames and rank 0 writes the outputs.

    Returns ``{"step": last step, "history": logged rows}``.
    """
    out_dir = Path(out_dir)
    device = torch.device(options.device)
    torch.manual_seed(options.seed)
    distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
    rank = torch.distributed.get_rank() if distributed else 0
    world_size = torch.distributed.get_world_size() if distributed else 1
    model = Detector(config).to(device).train()
    state = None
    if resume and (out_dir / CHECKPOINT).exists():
        state = load_checkpoint(out_dir / CHECKPOINT, map_location=device)
    frozen = _initialise(model, options, state, device, rank)
    if options.sync_bn and world_size > 1:
        if device.type != "cuda":
            raise ValueError("sync_bn: torch's SyncBatchNorm runs on CUDA devices only; train on the CPU without it")
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    network = model
    if distributed:
        network = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda"
                                                            else None)
    optimizer, scheduler = build_optimizer(model, options)
    use_amp = device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    step = state["step"] if state else 0
    history = list(state["history"]) if state else []
    stop = min(options.total_steps, options.stop_at if options.stop_at is not None else options.total_steps)
    sampler = StepSampler(len(dataset), options.batch_size, options.seed, step, stop, rank, world_size)
    loader = DataLoader(dataset, batch_sampler=sampler, collate_fn=collate, num_workers=options.workers)
    batches = iter(loader)  # draws the loader's base seed from the global RNG, before any restored state
    if state:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        scaler.load_state_dict(state["scaler"])
        set_rng_state(state["rng"])
    bar = tqdm(total=stop, initial=step, desc=f"train {config.name}",
               disable=None if options.progress and rank == 0 else True)   # None: off unless stderr is a TTY

    def checkpoint():
        if rank != 0:
            return
        save_checkpoint(out_dir / CHECKPOINT, {
            "model": model.state_dict(), "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
            "scaler": scaler.state_dict(), "rng": rng_state(), "step": step, "history": history,
            "config": config.to_dict(), "options": dataclasses.asdict(options), "frozen": frozen})
        write_csv(out_dir / "losses.csv", history)
        write_png(out_dir / "losses.png", history, f"{config.name} ({config.dataset}, {config.size})")

    for batch in batches:
        started = time.perf_counter()
        batch = batch.to(device)
        with torch.autocast(device.type, dtype=torch.float16, enabled=use_amp):
            losses = network(batch)
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(losses["total"]).backward()
        scaler.unscale_(optimizer)
        branch_norms = branch_grad_norms(model)
        grad_norm = torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad],
                                                   options.grad_clip)
        scaler.step(optimizer)
        scaler.update()
        scheduler.step()
        step += 1
        row = {"step": step, "lr": options.lr * schedule_factor(step, options),
               "grad_norm": float(grad_norm), **branch_norms, "seconds": time.perf_counter() - started}
        row.update({f"loss/{k}": float(v.detach()) for k, v in losses.items()})
        if not math.isfinite(row["loss/total"]):
            raise FloatingPointError(f"non-finite loss at step {step}: {row}")
        if validate is not None and options.validate_every and step % options.validate_every == 0:
            model.eval()
            row.update({f"val/{k}": float(v) for k, v in validate(model, step).items()})
            model.train()
        history.append(row)
        bar.update(1)
        bar.set_postfix(loss=f"{row['loss/total']:.3f}")
        if step % options.checkpoint_every == 0 or step == stop:
            checkpoint()
    bar.close()
    if options.precise_bn_batches and step == options.total_steps and stop == options.total_steps:
        precise_batch_norm(network, dataset, options, device)
        checkpoint()
    if step == 0 or not (out_dir / CHECKPOINT).exists():
        checkpoint()
    return {"step": step, "history": history, "model": model}


def _initialise(model: Detector, options: TrainOptions, state: dict | None, device, rank: int) -> list[str]:
    """Start a fresh run from ``options.init_from`` (printing what was loaded) and freeze what it loaded when asked;
    a resumed run freezes the parameters its checkpoint lists. Returns the frozen parameter names."""
    if state is not None:
        frozen = list(state.get("frozen", []))
    elif options.init_from is not None:
        report = load_matching(model, load_checkpoint(options.init_from, map_location=device)["model"])
        if rank == 0:
            print("\n".join(report.summary(options.init_from)))
        frozen = list(report.loaded) if options.freeze_loaded else []
    else:
        frozen = []
    names = set(frozen)
    for name, parameter in model.named_parameters():
        parameter.requires_grad_(name not in names)
    return [name for name, _ in model.named_parameters() if name in names]


@torch.no_grad()
def precise_batch_norm(network: torch.nn.Module, dataset: FrameDataset, options: TrainOptions, device) -> None:
    """Replace the BN running statistics by their average over ``precise_bn_batches`` training batches."""
    norms = [m for m in network.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    momenta = [norm.momentum for norm in norms]
    for norm in norms:
        norm.reset_running_stats()
        norm.momentum = None  # cumulative average
    sampler = StepSampler(len(dataset), options.batch_size, options.seed + 1, 0, options.precise_bn_batches)
    network.train()
    for batch in DataLoader(dataset, batch_sampler=sampler, collate_fn=collate, num_workers=options.workers):
        network(batch.to(device))
    for norm, momentum in zip(norms, momenta):
        norm.momentum = momentum
