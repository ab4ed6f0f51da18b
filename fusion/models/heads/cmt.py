"""CMT head (Cross-Modal Transformer): learned 3-D reference points as object queries, a transformer decoder over
position-encoded BEV tokens and (CMT) image tokens, Hungarian assignment. CMT-L is this head on a LiDAR BEV alone.

Frames: reference points and predicted centres live in the BEV box ``[x0, x1) x [y0, y1) x [z0, z1)`` of the
Cartesian grid (ego frame: x forward, y left, z up), normalised to ``[0, 1]^3``. Each BEV token's position encoding
is an MLP of the sine encoding of its cell centre; each query's, the same of its reference point. Each image token
(one per feature pixel) is encoded by the ego points at the ``depth_bins`` ranges along the pixel's ray — the camera's
true ray from calibkit's table, moved by ``cam_to_ego`` — normalised to the BEV box and passed through an MLP;
pixels with an invalid ray are masked out of the attention. A query refines
its reference point in logit space (``sigmoid(offset + logit(reference))``) and predicts height, log size, yaw
(sin, cos) and velocity as TransFusion's head does (:mod:`fusion.models.heads.box_coding`). No NMS.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from fusion.geometry.grids import CartesianGrid
from fusion.models.heads import box_coding
from fusion.models.heads.center_head import HEATMAP_PRIOR_BIAS
from fusion.models.heads.transfusion_head import QueryDecoderLayer, matched_query_losses, ranked_detections


def sine_encoding(positions: torch.Tensor, frequencies: int) -> torch.Tensor:
    """``[..., k]`` positions in [0, 1] -> ``[..., 2 * k * frequencies]`` of ``sin, cos(2 pi position 2^f)``."""
    scales = 2 * math.pi * 2.0 ** torch.arange(frequencies, device=positions.device, dtype=positions.dtype)
    angles = positions[..., None] * scales
    return torch.cat([angles.sin(), angles.cos()], dim=-1).flatten(-2)


def ray_coordinates(rays: torch.Tensor, cam_to_ego: torch.Tensor, depths: torch.Tensor,
                    grid: CartesianGrid) -> torch.Tensor:
    """Unit rays ``[B, N, h, w, 3]`` (camera frame), ``cam_to_ego [B, N, 4, 4]``, ranges ``[D]`` -> the ego points
    at those ranges along each ray, normalised to the BEV box (``(x - x0) / (x1 - x0)``, likewise y and z) and clamped
    to [-1, 2]: ``[B, N*h*w, D*3]`` (D points of (x, y, z) per pixel)."""
    points = rays[..., None, :] * depths[:, None]  # [B, N, h, w, D, 3] camera frame
    rotation, translation = cam_to_ego[..., :3, :3], cam_to_ego[..., :3, 3]
    ego = torch.einsum("bnij,bnhwdj->bnhwdi", rotation, points) + translation[:, :, None, None, None]
    low = ego.new_tensor((grid.x0, grid.y0, grid.z0))
    extent = ego.new_tensor((grid.x1, grid.y1, grid.z1)) - low
    return ((ego - low) / extent).clamp(-1.0, 2.0).flatten(-2).flatten(1, 3)


def _position_mlp(in_features: int, channels: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_features, channels), nn.ReLU(inplace=True), nn.Linear(channels, channels))


class CMTHead(nn.Module):
    """Args:
        in_channels: BEV channels; class_names: classes in label order; grid: the Cartesian grid of the BEV.
        num_queries: learned reference points; hidden / heads / ffn / dropout: decoder width and layers;
        layers: decoder layers (CMT: 6); frequencies: sine-encoding octaves per coordinate, from one period over the
            BEV box; None: up to the grid's Nyquist rate (``2^(F-1) = max(nx, ny) / 2``).
        image_channels: channels of the image features (CMT), 0 for CMT-L; depth_bins: ``(start, stop, step)`` of
        the ranges along each ray whose points encode an image token.
    """

    def __init__(self, in_channels: int, class_names: tuple[str, ...], grid: CartesianGrid, with_velocity: bool = True,
                 num_queries: int = 200, hidden: int = 128, heads: int = 8, ffn: int = 256, layers: int = 6,
                 dropout: float = 0.1, frequencies: int | None = None, box_weight: float = 0.25, score_threshold: float = 0.0,
                 image_channels: int = 0, depth_bins: tuple[float, float, float] = (1.0, 61.0, 4.0)):
        super().__init__()
        self.image_projection = self.image_position = None
        if image_channels:
            start, stop, step = depth_bins
            self.register_buffer("ray_depths", torch.arange(start, stop, step), persistent=False)
            self.image_projection = nn.Conv2d(image_channels, hidden, 1)
            self.image_position = _position_mlp(3 * self.ray_depths.numel(), hidden)
        self.class_names = tuple(class_names)
        self.grid = grid
        self.with_velocity = with_velocity
        self.frequencies = frequencies or max(1, int(math.log2(max(grid.nx, grid.ny))))
        self.bev_projection = nn.Conv2d(in_channels, hidden, 1)
        self.bev_position = _position_mlp(4 * self.frequencies, hidden)
        self.reference_points = nn.Embedding(num_queries, 3)
        nn.init.uniform_(self.reference_points.weight, 0.0, 1.0)
        self.query_position = _position_mlp(6 * self.frequencies, hidden)
        self.layers = nn.ModuleList(QueryDecoderLayer(hidden, heads, ffn, dropout) for _ in range(layers))
        self.classifier = nn.Linear(hidden, len(class_names))
        nn.init.constant_(self.classifier.bias, HEATMAP_PRIOR_BIAS)
        self.regressor = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
                                       nn.Linear(hidden, 2 + 1 + 3 + 2 + 2))  # centre offset, z, size, yaw, velocity
        self.box_weight = box_weight
        self.score_threshold = score_threshold
        weights = (1.0,) * 8 + ((0.2, 0.2) if with_velocity else (0.0, 0.0))
        self.register_buffer("code_weights", torch.tensor(weights), persistent=False)

    def bev_tokens(self, bev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[B, C, ny, nx]`` -> tokens and their position encodings, each ``[B, ny*nx, hidden]`` (row-major)."""
        batch, _, height, width = bev.shape
        rows, cols = torch.meshgrid(torch.arange(height, device=bev.device), torch.arange(width, device=bev.device),
                                    indexing="ij")
        centres = torch.stack([(cols + 0.5) / width, (rows + 0.5) / height], -1).reshape(-1, 2).to(bev.dtype)
        position = self.bev_position(sine_encoding(centres, self.frequencies))
        return self.bev_projection(bev).flatten(2).transpose(1, 2), position.expand(batch, -1, -1)

    def image_tokens(self, features: torch.Tensor, rays: torch.Tensor, valid: torch.Tensor,
                     cam_to_ego: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Image features ``[B, N, C, h, w]``, unit rays ``[B, N, h, w, 3]`` (camera frame) and their validity
        ``[B, N, h, w]``, ``cam_to_ego [B, N, 4, 4]`` -> tokens and position encodings ``[B, N*h*w, hidden]`` and
        the masked tokens ``[B, N*h*w]``."""
        batch, cams = features.shape[:2]
        tokens = self.image_projection(features.flatten(0, 1))  # [B*N, hidden, h, w]
        tokens = tokens.view(batch, cams, *tokens.shape[1:]).permute(0, 1, 3, 4, 2).flatten(1, 3)
        coordinates = ray_coordinates(rays, cam_to_ego, self.ray_depths.to(rays.dtype), self.grid)
        position = self.image_position(coordinates.to(tokens.dtype))
        return tokens, position, ~valid.flatten(1)

    def forward(self, bev: torch.Tensor, image: tuple[torch.Tensor, ...] | None = None) -> dict[str, torch.Tensor]:
        """``[B, C, ny, nx]`` and, for CMT, the image's ``(features, rays, valid, cam_to_ego)`` (see
        :meth:`image_tokens`) -> class logits ``[B, P, n_cls]``, centres ``[B, P, 2]`` (cell units), codes
        ``[B, P, 10]``."""
        tokens, token_pos = self.bev_tokens(bev)
        batch = bev.shape[0]
        ignored = None
        if image is not None:
            image_tokens, image_pos, image_ignored = self.image_tokens(*image)
            ignored = torch.cat([image_ignored.new_zeros(batch, tokens.shape[1]), image_ignored], dim=1)
            tokens, token_pos = torch.cat([tokens, image_tokens], 1), torch.cat([token_pos, image_pos], 1)
        reference = self.reference_points.weight.to(bev.dtype)  # [P, 3] normalised (x, y, z)
        query_pos = self.query_position(sine_encoding(reference, self.frequencies)).expand(batch, -1, -1)
        query = torch.zeros_like(query_pos)
        for layer in self.layers:
            query = layer(query, query_pos, tokens, token_pos, ignored)
        out = self.regressor(query)
        logit = torch.logit(reference[:, :2].clamp(1e-4, 1 - 1e-4))
        centre = torch.sigmoid(out[..., :2] + logit) * bev.new_tensor((self.grid.nx, self.grid.ny))  # cell units
        codes = torch.cat([torch.zeros_like(out[..., :2]), out[..., 2:8],
                           out[..., 8:10] if self.with_velocity else torch.zeros_like(out[..., 8:10])], dim=-1)
        return {"class_logits": self.classifier(query), "centres": centre, "codes": codes}

    def _boxes(self, output) -> torch.Tensor:
        return box_coding.decode(output["codes"].float(), output["centres"].float(), self.grid)

    def loss(self, output, boxes: list[torch.Tensor], labels: list[torch.Tensor]) -> dict[str, torch.Tensor]:
        """Focal class loss over every query and L1 box loss over the Hungarian-matched ones, per positive."""
        class_loss, box_loss, positives = matched_query_losses(output, self._boxes(output), boxes, labels,
                                                               self.grid, self.code_weights)
        normaliser = max(positives, 1)
        return {"class": class_loss / normaliser, "box": self.box_weight * box_loss / normaliser}

    @torch.no_grad()
    def decode(self, output) -> list[dict[str, torch.Tensor]]:
        scores, labels = torch.sigmoid(output["class_logits"].float()).max(-1)
        boxes = self._boxes(output)
        return ranked_detections(boxes, scores, labels, self.score_threshold)
