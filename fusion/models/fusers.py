"""Camera-LiDAR BEV fusion: a pluggable correction of the camera BEV, then concatenation and a conv fuser.

Every variant of the paper's fusion ablation is ``ConvFuser([correction(camera, lidar), lidar])``:

* ``concat``: no correction (BEVFusion's ConvFuser);
* ``se``: squeeze-and-excitation on the camera BEV (SELayer);
* ``gated``: a per-cell, per-channel gate ``sigmoid(conv([camera; lidar]))`` on the camera BEV;
* ``cross_attention``: each LiDAR cell queries the camera BEV in a local window (multi-head);
* ``da_wcm``: CBAM on the camera BEV only (GA-HF).

All tensors are Cartesian BEV ``[B, C, ny, nx]``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from fusion.models.attention import CBAM, SELayer


def conv_bn_relu(in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1) -> nn.Sequential:
    """``kxk`` conv (no bias) + BN + ReLU."""
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, kernel_size, stride, kernel_size // 2, bias=False),
                         nn.BatchNorm2d(out_channels, eps=1e-3, momentum=0.01), nn.ReLU(inplace=True))


class NoCorrection(nn.Module):
    def forward(self, camera: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
        return camera


class SECorrection(nn.Module):
    def __init__(self, camera_channels: int, lidar_channels: int, reduction: int = 16):
        super().__init__()
        self.se = SELayer(camera_channels, reduction)

    def forward(self, camera: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
        return self.se(camera)


class GatedCorrection(nn.Module):
    def __init__(self, camera_channels: int, lidar_channels: int):
        super().__init__()
        self.gate = nn.Conv2d(camera_channels + lidar_channels, camera_channels, 3, padding=1)

    def forward(self, camera: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
        return camera * torch.sigmoid(self.gate(torch.cat([camera, lidar], dim=1)))


class LocalCrossAttention(nn.Module):
    """LiDAR-query / camera-key cross-attention over a ``window x window`` neighbourhood, residual on the camera BEV."""

    def __init__(self, camera_channels: int, lidar_channels: int, heads: int = 4, window: int = 5):
        super().__init__()
        if camera_channels % heads:
            raise ValueError(f"camera channels {camera_channels} not divisible by {heads} heads")
        self.heads, self.window = heads, window
        self.query = nn.Conv2d(lidar_channels, camera_channels, 1)
        self.key = nn.Conv2d(camera_channels, camera_channels, 1)
        self.value = nn.Conv2d(camera_channels, camera_channels, 1)
        self.out = nn.Conv2d(camera_channels, camera_channels, 1)

    def forward(self, camera: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = camera.shape
        head_dim = channels // self.heads
        taps = self.window * self.window

        def windows(x):  # [B, C, H, W] -> [B, heads, head_dim, taps, H*W]
            x = F.unfold(x, self.window, padding=self.window // 2)
            return x.view(batch, self.heads, head_dim, taps, height * width)

        query = self.query(lidar).view(batch, self.heads, head_dim, 1, height * width)
        logits = (query * windows(self.key(camera))).sum(2) / head_dim**0.5  # [B, heads, taps, H*W]
        attended = (logits.softmax(dim=2)[:, :, None] * windows(self.value(camera))).sum(3)
        return camera + self.out(attended.reshape(batch, channels, height, width))


class DAWCMCorrection(nn.Module):
    """GA-HF's dual-attention warping correction; ``spatial_map`` holds the last ``M_s`` ``[B, 1, ny, nx]``."""

    def __init__(self, camera_channels: int, lidar_channels: int, reduction: int = 16, spatial_first: bool = True,
                 batch_norm: bool = False):
        super().__init__()
        self.cbam = CBAM(camera_channels, reduction, spatial_first=spatial_first, batch_norm=batch_norm)

    @property
    def spatial_map(self) -> torch.Tensor | None:
        return self.cbam.spatial_map

    def forward(self, camera: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
        return self.cbam(camera)


CORRECTIONS = {
    "concat": NoCorrection,
    "se": SECorrection,
    "gated": GatedCorrection,
    "cross_attention": LocalCrossAttention,
    "da_wcm": DAWCMCorrection,
}


class CameraLidarFuser(nn.Module):
    """``[B, Cc, ny, nx]`` camera + ``[B, Cl, ny, nx]`` LiDAR -> ``[B, out, ny, nx]``."""

    def __init__(self, kind: str, camera_channels: int, lidar_channels: int, out_channels: int, **options):
        super().__init__()
        if kind not in CORRECTIONS:
            raise ValueError(f"unknown fusion {kind!r}; choose from {sorted(CORRECTIONS)}")
        self.correction = CORRECTIONS[kind](camera_channels, lidar_channels, **options) if kind != "concat" \
            else NoCorrection()
        self.fuse = conv_bn_relu(camera_channels + lidar_channels, out_channels)

    def forward(self, camera: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
        return self.fuse(torch.cat([self.correction(camera, lidar), lidar], dim=1))
