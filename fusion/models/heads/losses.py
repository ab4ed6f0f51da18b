"""Focal losses of the CenterPoint and TransFusion heads."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def gaussian_focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 2.0, gamma: float = 4.0) -> torch.Tensor:
    """CornerNet focal loss on Gaussian heatmaps, normalised by the number of peaks (``target == 1``).

    ``L = -1/N [ sum_{y=1} (1-p)^alpha log p + sum_{y<1} (1-y)^gamma p^alpha log(1-p) ]``, p clamped to
    [1e-4, 1 - 1e-4]. Any shape.
    """
    p = torch.sigmoid(logits.float()).clamp(1e-4, 1 - 1e-4)
    positive = target.eq(1).float()
    positive_loss = torch.log(p) * (1 - p).pow(alpha) * positive
    negative_loss = torch.log(1 - p) * p.pow(alpha) * (1 - target).pow(gamma) * (1 - positive)
    return -(positive_loss.sum() + negative_loss.sum()) / positive.sum().clamp_min(1)


def sigmoid_focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    """Element-wise sigmoid focal loss (RetinaNet), summed; targets in {0, 1}."""
    p = torch.sigmoid(logits.float())
    ce = F.binary_cross_entropy_with_logits(logits.float(), target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    weight = (alpha * target + (1 - alpha) * (1 - target)) * (1 - p_t).pow(gamma)
    return (weight * ce).sum()
