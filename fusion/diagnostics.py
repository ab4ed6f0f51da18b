"""Is the camera stream alive? Depth and lifting diagnostics of a detector's camera stream over a dataset.

* ``depth_entropy``: mean normalised entropy ``H(p) / log D`` of the per-pixel depth distributions (1 = uniform,
  0 = all mass in one bin: a collapsed distribution).
* ``depth_error``: median ``|E_p[d] - d_lidar|`` (metres) over the feature pixels with a LiDAR depth target
  (:mod:`fusion.geometry.depth_targets`: LiDAR points seen through each pixel's own ray, so the camera's true
  model, the crop and any augmentation are respected); ``depth_error_constant``: the same statistic for the best
  constant depth (the constant that minimises it); ``depth_error_ratio``: their ratio (< 1: the network's depth
  carries information).
* ``outside_mass``: the share of the lifted depth mass (valid pixels) that falls outside the lift grid (range or
  z slab) and is discarded by the splat.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch.utils.data import DataLoader

from fusion.batch import collate
from fusion.inference import sequential_batches


def normalised_entropy(probabilities: torch.Tensor, dim: int) -> torch.Tensor:
    """Entropy of distributions along ``dim`` divided by ``log(size)``; the other dimensions are kept."""
    size = probabilities.shape[dim]
    logs = torch.log(probabilities.clamp_min(1e-30))
    return -(probabilities * logs).sum(dim=dim) / math.log(size)


def best_constant_error(targets: np.ndarray) -> tuple[float, float]:
    """``(c, median |t - c|)`` for the constant ``c`` that minimises the median absolute error over ``targets``:
    the centre of the shortest interval holding more than half of the sorted values."""
    values = np.sort(np.asarray(targets, dtype=np.float64))
    if values.size == 0:
        return math.nan, math.nan
    half = values.size // 2 + 1
    widths = values[half - 1:] - values[: values.size - half + 1]
    start = int(np.argmin(widths))
    constant = 0.5 * (values[start] + values[start + half - 1])
    return float(constant), float(np.median(np.abs(values - constant)))


def lifted_mass(probabilities: torch.Tensor, index: torch.Tensor, valid: torch.Tensor,
                num_cells: int) -> tuple[float, float]:
    """``(discarded, total)`` depth mass of the valid pixels: what the splat discards, and all of it.

    Args: probabilities ``[B, N, D, h, w]``, index ``[B, N*D*h*w]`` (``num_cells`` = discarded, in the order of
    ``[N, D, h, w]``), valid ``[B, N, h, w]``.
    """
    mass = probabilities * valid[:, :, None].to(probabilities.dtype)
    discarded = index.view(probabilities.shape) == num_cells
    return float((mass * discarded).sum()), float(mass.sum())


class CameraDiagnostics:
    """Accumulates the module docstring's figures over batches: ``add(model, batch)``, then ``result()``."""

    def __init__(self):
        self.entropy_sum, self.pixels, self.outside_sum, self.outside_total = 0.0, 0, 0.0, 0.0
        self.errors: list[np.ndarray] = []
        self.targets: list[np.ndarray] = []

    @torch.no_grad()
    def add(self, model, batch, stream=None) -> None:
        """Add one batch (``stream``: its camera stream when already computed)."""
        stream = stream if stream is not None else model.camera_stream(batch)
        transform = model.view_transform
        probabilities = stream.depth_logits.float().softmax(dim=2)
        valid = batch.ray_valid
        self.entropy_sum += float(normalised_entropy(probabilities, dim=2)[valid].sum())
        self.pixels += int(valid.sum())
        discarded, total = lifted_mass(probabilities, stream.index, valid, transform.grid.num_cells)
        self.outside_sum += discarded
        self.outside_total += total
        targets, bins = model.lidar_depth_targets(batch)
        counted = bins >= 0
        expected = (probabilities * transform.depths[None, None, :, None, None]).sum(dim=2)
        self.errors.append((expected[counted] - targets[counted]).abs().cpu().double().numpy())
        self.targets.append(targets[counted].cpu().double().numpy())

    def result(self) -> dict[str, float]:
        targets = np.concatenate(self.targets) if self.targets else np.zeros(0)
        errors = np.concatenate(self.errors) if self.errors else np.zeros(0)
        _, constant = best_constant_error(targets)
        error = float(np.median(errors)) if errors.size else math.nan
        return {"depth_entropy": self.entropy_sum / self.pixels if self.pixels else math.nan,
                "depth_error": error, "depth_error_constant": constant,
                "depth_error_ratio": error / constant if constant > 0 else math.nan,
                "depth_targets": float(targets.size),
                "outside_mass": self.outside_sum / self.outside_total if self.outside_total > 0 else math.nan}


def camera_diagnostics(model, dataset, batch_size: int = 2, device: str = "cpu") -> dict[str, float]:
    """:class:`CameraDiagnostics` of ``model`` over every frame of ``dataset`` (no augmentation)."""
    model.eval()
    diagnostics = CameraDiagnostics()
    for batch in DataLoader(dataset, batch_sampler=sequential_batches(len(dataset), batch_size), collate_fn=collate):
        diagnostics.add(model, batch.to(device))
    return diagnostics.result()
