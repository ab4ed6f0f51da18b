"""CenterPoint head: per-task class heatmaps plus centre offset / height / size / rotation / velocity regression.

Input is the decoded Cartesian BEV ``[B, C, ny, nx]`` on ``grid`` (one head cell per BEV cell). Training returns
``{"heatmap": Gaussian focal loss, "box": 0.25 * L1}``; decoding returns per sample
``{"boxes": [K, 9], "scores": [K], "labels": [K]}`` (box layout in :mod:`fusion.models.heads.box_coding`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from fusion.geometry.grids import CartesianGrid
from fusion.models.fusers import conv_bn_relu
from fusion.models.heads import box_coding
from fusion.models.heads.losses import gaussian_focal_loss
from fusion.models.heads.targets import center_targets
from fusion.ops.nms import circle_nms

HEATMAP_PRIOR_BIAS = -2.19  # -log((1 - 0.1) / 0.1)
REGRESSION = {"reg": 2, "height": 1, "dim": 3, "rot": 2, "vel": 2}


def _separate_head(in_channels: int, out_channels: int, num_convs: int) -> nn.Sequential:
    layers = [conv_bn_relu(in_channels, in_channels) for _ in range(num_convs - 1)]
    return nn.Sequential(*layers, nn.Conv2d(in_channels, out_channels, 3, padding=1))


class CenterHead(nn.Module):
    """Args:
        in_channels: BEV channels.
        class_names: all classes, in label order.
        tasks: groups of class names, one heatmap branch each.
        grid: the Cartesian grid of the input BEV.
        with_velocity: regress (vx, vy); otherwise velocity is predicted as 0 and not trained.
        nms_radius: per-task circle-NMS threshold on the squared centre distance (m^2).
    """

    def __init__(self, in_channels: int, class_names: tuple[str, ...], tasks: tuple[tuple[str, ...], ...],
                 grid: CartesianGrid, with_velocity: bool = True, shared_channels: int = 64, num_convs: int = 2,
                 nms_radius: tuple[float, ...] | None = None, min_radius: int = 2, min_overlap: float = 0.1,
                 max_objects: int = 500, box_weight: float = 0.25, code_weights: tuple[float, ...] | None = None,
                 score_threshold: float = 0.1, topk: int = 500, max_detections: int = 83):
        super().__init__()
        self.class_names = tuple(class_names)
        self.task_labels = [[self.class_names.index(name) for name in task] for task in tasks]
        self.grid = grid
        self.with_velocity = with_velocity
        self.shared = conv_bn_relu(in_channels, shared_channels)
        self.heads = nn.ModuleList()
        for task in tasks:
            branches = {name: _separate_head(shared_channels, size, num_convs) for name, size in REGRESSION.items()
                        if with_velocity or name != "vel"}
            branches["heatmap"] = _separate_head(shared_channels, len(task), num_convs)
            nn.init.constant_(branches["heatmap"][-1].bias, HEATMAP_PRIOR_BIAS)
            self.heads.append(nn.ModuleDict(branches))
        self.nms_radius = tuple(nms_radius) if nms_radius is not None else (1.0,) * len(tasks)
        self.min_radius, self.min_overlap, self.max_objects = min_radius, min_overlap, max_objects
        self.box_weight = box_weight
        weights = code_weights or (1.0,) * 8 + (0.2, 0.2)
        if not with_velocity:
            weights = tuple(weights[:8]) + (0.0, 0.0)
        self.register_buffer("code_weights", torch.tensor(weights, dtype=torch.float32), persistent=False)
        self.score_threshold, self.topk, self.max_detections = score_threshold, topk, max_detections

    def forward(self, bev: torch.Tensor) -> list[dict[str, torch.Tensor]]:
        """``[B, C, ny, nx]`` -> per task ``{"heatmap": [B, n_t, ny, nx] logits, "codes": [B, 10, ny, nx]}``."""
        shared = self.shared(bev)
        outputs = []
        for head in self.heads:
            parts = [head[name](shared) for name in ("reg", "height", "dim", "rot")]
            parts.append(head["vel"](shared) if self.with_velocity else shared.new_zeros(shared.shape[0], 2,
                                                                                        *shared.shape[2:]))
            outputs.append({"heatmap": head["heatmap"](shared), "codes": torch.cat(parts, dim=1)})
        return outputs

    # -- training ---------------------------------------------------------------------------------------------
    def targets(self, boxes: torch.Tensor, labels: torch.Tensor, task: int):
        """One sample's targets for one task (see :func:`fusion.models.heads.targets.center_targets`)."""
        return center_targets(boxes, labels, self.task_labels[task], self.grid, self.min_radius, self.min_overlap,
                              self.max_objects)

    def loss(self, outputs, boxes: list[torch.Tensor], labels: list[torch.Tensor]) -> dict[str, torch.Tensor]:
        """Focal heatmap loss and weighted L1 box loss, summed over tasks."""
        heatmap_loss, box_loss = 0.0, 0.0
        for task, output in enumerate(outputs):
            device = output["heatmap"].device
            per_sample = [self.targets(b, l, task) for b, l in zip(boxes, labels)]
            heatmap, index, mask, codes = (torch.stack(t).to(device) for t in zip(*per_sample))
            heatmap_loss = heatmap_loss + gaussian_focal_loss(output["heatmap"], heatmap)
            predicted = output["codes"].flatten(2).gather(2, index[:, None].expand(-1, box_coding.CODE_DIM, -1))
            known = torch.isfinite(codes)  # unknown velocities (NaN) are not trained
            error = (predicted.permute(0, 2, 1).float() - codes.nan_to_num()).abs() * known * mask[..., None] \
                * self.code_weights
            box_loss = box_loss + error.sum() / (mask.sum() + 1e-4)
        return {"heatmap": heatmap_loss, "box": self.box_weight * box_loss}

    # -- inference --------------------------------------------------------------------------------------------
    @torch.no_grad()
    def decode(self, outputs) -> list[dict[str, torch.Tensor]]:
        batch = outputs[0]["heatmap"].shape[0]
        results = [{"boxes": [], "scores": [], "labels": []} for _ in range(batch)]
        for task, output in enumerate(outputs):
            heat = torch.sigmoid(output["heatmap"].float())
            heat = heat * (F.max_pool2d(heat, 3, 1, 1) == heat)
            classes, height, width = heat.shape[1:]
            scores, flat = heat.flatten(1).topk(min(self.topk, heat[0].numel()), dim=1)
            label, cell = flat // (height * width), flat % (height * width)
            cells = torch.stack([cell % width, cell // width], dim=-1).float()
            codes = output["codes"].float().flatten(2).gather(2, cell[:, None].expand(-1, box_coding.CODE_DIM, -1))
            boxes = box_coding.decode(codes.permute(0, 2, 1), cells, self.grid)
            task_labels = torch.tensor(self.task_labels[task], device=label.device)
            for b in range(batch):
                keep = scores[b] > self.score_threshold
                kept = circle_nms(boxes[b, keep, :2], scores[b, keep], self.nms_radius[task], self.max_detections)
                results[b]["boxes"].append(boxes[b, keep][kept])
                results[b]["scores"].append(scores[b, keep][kept])
                results[b]["labels"].append(task_labels[label[b, keep][kept]])
        return [{key: torch.cat(value) for key, value in result.items()} for result in results]
