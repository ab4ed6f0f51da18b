"""In-memory batch consumed by :class:`fusion.models.detector.Detector` (what a store-reading Dataset produces).

Frames: points and boxes in the ego frame (x forward, y left, z up); rays in each camera's frame (OpenCV: x right,
y down, z forward). Camera tensors are None for LiDAR-only models, LiDAR tensors None for camera-only ones.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch


@dataclass
class Batch:
    """Attributes:
        images: ``[B, N, 3, H, W]`` RGB in [0, 1], already cropped/resized to the network input.
        rays: ``[B, N, h, w, 3]`` rays of the feature pixels (``h = H / 16``), from
            :func:`fusion.geometry.rays.feature_ray_table` of the camera's true model, or of its pinhole approximation
            for BEVDet (config ``camera.ray_model``).
        ray_valid: ``[B, N, h, w]`` bool.
        cam_to_ego: ``[B, N, 4, 4]`` camera-to-ego transforms.
        points: ``[P, F]`` LiDAR points (x, y, z, intensity, ...) of all samples.
        point_batch: ``[P]`` long sample index of each point.
        boxes: per sample ``[M_b, 9]`` ``(x, y, z, l, w, h, yaw, vx, vy)``, z = box centre; None at inference.
        labels: per sample ``[M_b]`` long class index; None at inference.
        tokens: per sample identifier (nuScenes sample token).
    """

    images: torch.Tensor | None = None
    rays: torch.Tensor | None = None
    ray_valid: torch.Tensor | None = None
    cam_to_ego: torch.Tensor | None = None
    points: torch.Tensor | None = None
    point_batch: torch.Tensor | None = None
    boxes: list[torch.Tensor] | None = None
    labels: list[torch.Tensor] | None = None
    tokens: list[str] | None = None

    @property
    def batch_size(self) -> int:
        if self.images is not None:
            return self.images.shape[0]
        if self.boxes is not None:
            return len(self.boxes)
        if self.tokens is not None:
            return len(self.tokens)
        return int(self.point_batch.max()) + 1 if self.point_batch is not None and self.point_batch.numel() else 0

    def to(self, device) -> "Batch":
        """A copy with every tensor on ``device``."""
        moved = {}
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, torch.Tensor):
                moved[field.name] = value.to(device)
            elif isinstance(value, list) and value and isinstance(value[0], torch.Tensor):
                moved[field.name] = [v.to(device) for v in value]
        return replace(self, **moved)


@dataclass
class Sample:
    """One frame, as a Dataset returns it; :func:`collate` stacks samples into a :class:`Batch`.

    Shapes as in :class:`Batch` without the leading B (``points [P, F]``, ``boxes [M, 9]``, ``labels [M]``).
    """

    token: str
    images: torch.Tensor | None = None
    rays: torch.Tensor | None = None
    ray_valid: torch.Tensor | None = None
    cam_to_ego: torch.Tensor | None = None
    points: torch.Tensor | None = None
    boxes: torch.Tensor | None = None
    labels: torch.Tensor | None = None


def collate(samples: list[Sample]) -> Batch:
    """Stack camera tensors, concatenate points (with their sample index), keep boxes per sample."""
    first = samples[0]
    stack = lambda name: torch.stack([getattr(s, name) for s in samples])  # noqa: E731
    batch = Batch(tokens=[s.token for s in samples])
    if first.images is not None:
        batch.images, batch.rays, batch.ray_valid, batch.cam_to_ego = (stack(n) for n in
                                                                        ("images", "rays", "ray_valid", "cam_to_ego"))
    if first.points is not None:
        batch.points = torch.cat([s.points for s in samples])
        batch.point_batch = torch.cat([torch.full((len(s.points),), i, dtype=torch.long)
                                       for i, s in enumerate(samples)])
    if first.boxes is not None:
        batch.boxes = [s.boxes for s in samples]
        batch.labels = [s.labels for s in samples]
    return batch
