"""TransFusion(-L) head: heatmap-initialised object queries, one transformer decoder layer, Hungarian assignment.

Input is the decoded Cartesian BEV ``[B, C, ny, nx]`` on ``grid``. Query positions and predicted centres are in cell
units ``(u, v)`` (``x = x0 + u*dx``). No NMS at test time.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment
from torch import nn

from fusion.geometry.grids import CartesianGrid
from fusion.models.heads import box_coding
from fusion.models.heads.center_head import HEATMAP_PRIOR_BIAS
from fusion.models.heads.losses import gaussian_focal_loss, sigmoid_focal_loss
from fusion.models.heads.targets import center_targets


def hungarian_match(class_logits: torch.Tensor, centres: torch.Tensor, gt_labels: torch.Tensor,
                    gt_centres: torch.Tensor, extent: tuple[float, float], class_weight: float = 0.15,
                    centre_weight: float = 0.25, alpha: float = 0.25, gamma: float = 2.0):
    """Optimal one-to-one assignment of queries to ground truth (scipy ``linear_sum_assignment``).

    Cost = ``class_weight * focal cost(class of the GT) + centre_weight * L1(BEV centres / extent)``.

    Args:
        class_logits: ``[P, n_cls]``; centres: ``[P, 2]`` metres; gt_labels: ``[M]``; gt_centres: ``[M, 2]`` metres.
        extent: ``(x range, y range)`` normalising the centre distance.

    Returns:
        ``(query index [K], gt index [K])`` long with K = min(P, M), and the ``[P, M]`` cost matrix.
    """
    p = torch.sigmoid(class_logits.detach().float())[:, gt_labels]
    positive = -alpha * (1 - p).pow(gamma) * torch.log(p + 1e-12)
    negative = -(1 - alpha) * p.pow(gamma) * torch.log(1 - p + 1e-12)
    scale = centres.new_tensor(extent)
    l1 = torch.cdist(centres.detach().float() / scale, gt_centres.float() / scale, p=1)
    cost = class_weight * (positive - negative) + centre_weight * l1
    rows, cols = linear_sum_assignment(cost.cpu().numpy())
    as_long = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.long, device=class_logits.device)  # noqa: E731
    return as_long(rows), as_long(cols), cost


class _PositionEmbedding(nn.Module):
    """Learned embedding of ``[B, P, 2]`` positions -> ``[B, C, P]``."""

    def __init__(self, channels: int):
        super().__init__()
        self.net = nn.Sequential(nn.Conv1d(2, channels, 1), nn.BatchNorm1d(channels), nn.ReLU(inplace=True),
                                 nn.Conv1d(channels, channels, 1))

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        return self.net(positions.permute(0, 2, 1))


class QueryDecoderLayer(nn.Module):
    """Self-attention over the queries, cross-attention to the keys, FFN; post-norm; positions added to the queries
    and keys of both attentions (TransFusion's and CMT's decoder layer)."""

    def __init__(self, channels: int, heads: int, ffn: int, dropout: float):
        super().__init__()
        self.self_attention = nn.MultiheadAttention(channels, heads, dropout=dropout, batch_first=True)
        self.cross_attention = nn.MultiheadAttention(channels, heads, dropout=dropout, batch_first=True)
        self.ffn = nn.Sequential(nn.Linear(channels, ffn), nn.ReLU(inplace=True), nn.Dropout(dropout),
                                 nn.Linear(ffn, channels))
        self.norms = nn.ModuleList(nn.LayerNorm(channels) for _ in range(3))
        self.dropout = nn.Dropout(dropout)

    def forward(self, query, query_pos, key, key_pos, ignored=None):
        """query / query_pos ``[B, P, C]``, key / key_pos ``[B, T, C]``, ignored ``[B, T]`` (True = masked key)
        -> ``[B, P, C]``."""
        q = query + query_pos
        query = self.norms[0](query + self.dropout(self.self_attention(q, q, query)[0]))
        attended = self.cross_attention(query + query_pos, key + key_pos, key, key_padding_mask=ignored)[0]
        query = self.norms[1](query + self.dropout(attended))
        return self.norms[2](query + self.dropout(self.ffn(query)))


def _prediction(channels: int, out: int, hidden: int = 64) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(channels, hidden, 1), nn.BatchNorm1d(hidden), nn.ReLU(inplace=True),
                         nn.Conv1d(hidden, out, 1))


class TransFusionHead(nn.Module):
    """Args:
        in_channels: BEV channels; class_names: classes in label order; grid: Cartesian grid of the BEV.
        num_proposals: object queries; hidden: transformer width; heads / ffn / dropout: decoder layer.
    """

    def __init__(self, in_channels: int, class_names: tuple[str, ...], grid: CartesianGrid,
                 with_velocity: bool = True, num_proposals: int = 200, hidden: int = 128, heads: int = 8,
                 ffn: int = 256, dropout: float = 0.1, box_weight: float = 0.25, score_threshold: float = 0.0,
                 code_weights: tuple[float, ...] | None = None):
        super().__init__()
        self.class_names = tuple(class_names)
        self.grid = grid
        self.with_velocity = with_velocity
        self.num_proposals = num_proposals
        classes = len(class_names)
        self.shared = nn.Conv2d(in_channels, hidden, 3, padding=1)
        self.heatmap_head = nn.Sequential(nn.Conv2d(hidden, hidden, 3, padding=1, bias=False), nn.BatchNorm2d(hidden),
                                          nn.ReLU(inplace=True), nn.Conv2d(hidden, classes, 3, padding=1))
        nn.init.constant_(self.heatmap_head[-1].bias, HEATMAP_PRIOR_BIAS)
        self.class_encoding = nn.Conv1d(classes, hidden, 1)
        self.query_position = _PositionEmbedding(hidden)
        self.key_position = _PositionEmbedding(hidden)
        self.decoder = QueryDecoderLayer(hidden, heads, ffn, dropout)
        sizes = {"center": 2, "height": 1, "dim": 3, "rot": 2, "heatmap": classes}
        if with_velocity:
            sizes["vel"] = 2
        self.predictions = nn.ModuleDict({name: _prediction(hidden, size) for name, size in sizes.items()})
        nn.init.constant_(self.predictions["heatmap"][-1].bias, HEATMAP_PRIOR_BIAS)
        self.box_weight = box_weight
        self.score_threshold = score_threshold
        weights = code_weights or (1.0,) * 8 + (0.2, 0.2)
        if not with_velocity:
            weights = tuple(weights[:8]) + (0.0, 0.0)
        self.register_buffer("code_weights", torch.tensor(weights, dtype=torch.float32), persistent=False)

    def forward(self, bev: torch.Tensor) -> dict[str, torch.Tensor]:
        """``[B, C, ny, nx]`` -> dense heatmap ``[B, n_cls, ny, nx]``, query class logits ``[B, P, n_cls]``,
        centres ``[B, P, 2]`` (cell units), codes ``[B, P, 10]``, query scores and labels ``[B, P]``."""
        features = self.shared(bev)
        batch, channels, height, width = features.shape
        dense = self.heatmap_head(features)
        heat = torch.sigmoid(dense.detach())
        heat = heat * (F.max_pool2d(heat, 3, 1, 1) == heat)
        proposals = min(self.num_proposals, heat[0].numel())
        query_score, flat = heat.flatten(1).topk(proposals, dim=1)
        label, cell = flat // (height * width), flat % (height * width)
        flat_features = features.flatten(2)  # [B, C, HW]
        query = flat_features.gather(2, cell[:, None].expand(-1, channels, -1))
        one_hot = F.one_hot(label, dense.shape[1]).permute(0, 2, 1).to(query.dtype)
        query = query + self.class_encoding(one_hot)
        rows, cols = torch.meshgrid(torch.arange(height, device=bev.device), torch.arange(width, device=bev.device),
                                    indexing="ij")
        key_cells = torch.stack([cols, rows], -1).reshape(1, -1, 2).to(query.dtype) + 0.5
        query_cells = key_cells[0][cell]  # [B, P, 2] (u, v)
        query = self.decoder(query.permute(0, 2, 1), self.query_position(query_cells).permute(0, 2, 1),
                             flat_features.permute(0, 2, 1),
                             self.key_position(key_cells.expand(batch, -1, -1)).permute(0, 2, 1)).permute(0, 2, 1)
        out = {name: layer(query) for name, layer in self.predictions.items()}
        centres = out["center"].permute(0, 2, 1) + query_cells
        velocity = out["vel"] if self.with_velocity else query.new_zeros(batch, 2, proposals)
        codes = torch.cat([torch.zeros_like(out["center"]), out["height"], out["dim"], out["rot"], velocity], dim=1)
        return {"dense_heatmap": dense, "class_logits": out["heatmap"].permute(0, 2, 1), "centres": centres,
                "codes": codes.permute(0, 2, 1), "query_score": query_score, "query_label": label}

    def _boxes(self, output) -> torch.Tensor:
        """``[B, P, 9]`` boxes of the queries."""
        return box_coding.decode(output["codes"].float(), output["centres"].float(), self.grid)

    def loss(self, output, boxes: list[torch.Tensor], labels: list[torch.Tensor]) -> dict[str, torch.Tensor]:
        grid = self.grid
        class_loss, box_loss, positives = matched_query_losses(output, self._boxes(output), boxes, labels, grid,
                                                               self.code_weights)
        every_class = list(range(len(self.class_names)))
        heatmaps = torch.stack([center_targets(bx, lb, every_class, grid)[0] for bx, lb in zip(boxes, labels)])
        normaliser = max(positives, 1)
        return {"class": class_loss / normaliser, "box": self.box_weight * box_loss / normaliser,
                "heatmap": gaussian_focal_loss(output["dense_heatmap"], heatmaps.to(output["dense_heatmap"].device))}

    @torch.no_grad()
    def decode(self, output) -> list[dict[str, torch.Tensor]]:
        scores_all = torch.sigmoid(output["class_logits"].float()) * output["query_score"][..., None]
        scores_all = scores_all * F.one_hot(output["query_label"], scores_all.shape[-1])
        scores, labels = scores_all.max(-1)
        boxes = self._boxes(output)
        return ranked_detections(boxes, scores, labels, self.score_threshold)


def matched_query_losses(output: dict, predicted_boxes: torch.Tensor, boxes: list[torch.Tensor],
                         labels: list[torch.Tensor], grid: CartesianGrid, code_weights: torch.Tensor):
    """``(class loss, box loss, matched queries)`` of a set-prediction head: the focal class loss over every query
    and the weighted L1 box loss over the queries Hungarian-matched to the ground truth (both summed over the batch).
    ``output``: ``class_logits`` ``[B, P, K]``, ``centres`` ``[B, P, 2]`` (cells), ``codes`` ``[B, P, 10]``;
    ``predicted_boxes`` ``[B, P, 9]``."""
    class_loss, box_loss, positives = 0.0, 0.0, 0
    for b, (gt_boxes, gt_labels) in enumerate(zip(boxes, labels)):
        logits = output["class_logits"][b]
        target = torch.zeros_like(logits, dtype=torch.float32)
        if len(gt_boxes):
            gt_boxes, gt_labels = gt_boxes.to(logits.device).float(), gt_labels.to(logits.device)
            query, gt, _ = hungarian_match(logits, predicted_boxes[b, :, :2], gt_labels, gt_boxes[:, :2],
                                           (grid.x1 - grid.x0, grid.y1 - grid.y0))
            target[query, gt_labels[gt]] = 1.0
            gt_code = box_coding.encode(gt_boxes[gt], torch.zeros(len(gt), 2, device=logits.device), grid)
            predicted = torch.cat([output["centres"][b, query], output["codes"][b, query, 2:]], dim=1)
            known = torch.isfinite(gt_code)  # unknown velocities (NaN) are not trained
            box_loss = box_loss + ((predicted.float() - gt_code.nan_to_num()).abs() * known * code_weights).sum()
            positives += len(query)
        class_loss = class_loss + sigmoid_focal_loss(logits, target)
    return class_loss, box_loss, positives


def ranked_detections(boxes: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor,
                      threshold: float) -> list[dict[str, torch.Tensor]]:
    """Per sample, the queries scoring above ``threshold``, best first: boxes ``[B, P, 9]``, scores/labels ``[B, P]``."""
    results = []
    for b in range(boxes.shape[0]):
        keep = scores[b] > threshold
        order = torch.argsort(scores[b, keep], descending=True)
        results.append({"boxes": boxes[b, keep][order], "scores": scores[b, keep][order],
                        "labels": labels[b, keep][order]})
    return results
