"""Channel and spatial attention (CBAM, SE) used to correct warped camera BEV features.

GA-HF's DA-WCM is ``F' = M_s(F) * F``, ``F* = M_c(F') * F'`` (spatial gate first, no batch norm in ``M_s``: the
paper's equations); the reference CBAM applies the channel gate first and puts BN after the 7x7 conv. Both are options.
"""
from __future__ import annotations

import torch
from torch import nn


class ChannelAttention(nn.Module):
    """``M_c = sigmoid(MLP(avgpool(F)) + MLP(maxpool(F)))`` with a shared MLP ``C -> C/r -> C``; returns ``[B, C, 1, 1]``."""

    def __init__(self, channels: int, reduction: int = 16):
        super().__init__()
        hidden = max(1, channels // reduction)
        self.mlp = nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, channels, 1))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        average = features.mean(dim=(2, 3), keepdim=True)
        maximum = features.amax(dim=(2, 3), keepdim=True)
        return torch.sigmoid(self.mlp(average) + self.mlp(maximum))


class SpatialAttention(nn.Module):
    """``M_s = sigmoid(conv_kxk([mean_c(F); max_c(F)]))``, optionally with BN after the conv; returns ``[B, 1, H, W]``."""

    def __init__(self, kernel_size: int = 7, batch_norm: bool = False):
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel_size, padding=kernel_size // 2, bias=False)
        self.norm = nn.BatchNorm2d(1, momentum=0.01) if batch_norm else nn.Identity()

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        pooled = torch.cat([features.mean(dim=1, keepdim=True), features.amax(dim=1, keepdim=True)], dim=1)
        return torch.sigmoid(self.norm(self.conv(pooled)))


class CBAM(nn.Module):
    """Dual attention ``[B, C, H, W] -> [B, C, H, W]``; the last spatial map is kept in ``spatial_map`` ``[B, 1, H, W]``.

    Args:
        channels: feature channels.
        reduction: MLP reduction ratio r of the channel gate.
        kernel_size: size of the spatial-gate convolution.
        spatial_first: the paper's order (``M_s`` then ``M_c``); False gives the reference CBAM order.
        batch_norm: BN after the spatial convolution (reference CBAM); the paper has none.
    """

    def __init__(self, channels: int, reduction: int = 16, kernel_size: int = 7, spatial_first: bool = True,
                 batch_norm: bool = False):
        super().__init__()
        self.channel_gate = ChannelAttention(channels, reduction)
        self.spatial_gate = SpatialAttention(kernel_size, batch_norm)
        self.spatial_first = spatial_first
        self.spatial_map: torch.Tensor | None = None

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if self.spatial_first:
            spatial = self.spatial_gate(features)
            features = features * spatial
            features = features * self.channel_gate(features)
        else:
            features = features * self.channel_gate(features)
            spatial = self.spatial_gate(features)
            features = features * spatial
        self.spatial_map = spatial.detach()
        return features


class SELayer(nn.Module):
    """Squeeze-and-excitation: ``F * sigmoid(MLP(avgpool(F)))``, ``[B, C, H, W] -> [B, C, H, W]``."""

    def __init__(self, channels: int, reduction: int = 16):
        super().__init__()
        hidden = max(1, channels // reduction)
        self.mlp = nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, channels, 1))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return features * torch.sigmoid(self.mlp(features.mean(dim=(2, 3), keepdim=True)))
