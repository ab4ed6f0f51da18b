"""SECOND 2-D BEV backbone and SECONDFPN neck: ``[B, C, ny, nx] -> [B, sum(out_channels), ny/s0, nx/s0]``."""
from __future__ import annotations

import torch
from torch import nn

from fusion.models.fusers import conv_bn_relu


class SECOND(nn.Module):
    """Stages of ``conv(stride) + layers x conv``, each returning its output (one per stride)."""

    def __init__(self, in_channels: int, out_channels=(128, 256), layers=(5, 5), strides=(1, 2)):
        super().__init__()
        stages, width = [], in_channels
        for channels, count, stride in zip(out_channels, layers, strides):
            blocks = [conv_bn_relu(width, channels, 3, stride)] + [conv_bn_relu(channels, channels) for _ in range(count)]
            stages.append(nn.Sequential(*blocks))
            width = channels
        self.stages = nn.ModuleList(stages)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        outputs = []
        for stage in self.stages:
            x = stage(x)
            outputs.append(x)
        return outputs


class SECONDFPN(nn.Module):
    """Upsample every SECOND output by ``upsample_strides`` (transposed conv + BN + ReLU) and concatenate."""

    def __init__(self, in_channels=(128, 256), out_channels=(256, 256), upsample_strides=(1, 2)):
        super().__init__()
        self.deblocks = nn.ModuleList(
            nn.Sequential(nn.ConvTranspose2d(c_in, c_out, stride, stride, bias=False),
                          nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.01), nn.ReLU(inplace=True))
            for c_in, c_out, stride in zip(in_channels, out_channels, upsample_strides))
        self.out_channels = sum(out_channels)

    def forward(self, features: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat([deblock(x) for deblock, x in zip(self.deblocks, features)], dim=1)
