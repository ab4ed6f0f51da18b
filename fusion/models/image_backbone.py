"""ResNet-50 image backbone (torchvision) and an FPN neck fusing C4 and upsampled C5 at stride 16."""
from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn
from torchvision.models.resnet import Bottleneck

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def resnet50_trunk(width: int = 64) -> nn.Module:
    """ResNet-50 layout (3, 4, 6, 3 bottlenecks) with base width ``width``; 64 is torchvision's ``resnet50``.

    Returned modules keep torchvision's names (``conv1, bn1, layer1..4``), so its state dicts load into width 64.
    """
    if width == 64:
        trunk = torchvision.models.resnet50(weights=None)
    else:
        trunk = nn.Module()
        trunk.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        trunk.bn1 = nn.BatchNorm2d(width)
        trunk.relu = nn.ReLU(inplace=True)
        trunk.maxpool = nn.MaxPool2d(3, 2, 1)
        inplanes = width
        for index, (blocks, stride) in enumerate(zip((3, 4, 6, 3), (1, 2, 2, 2))):
            planes = width * 2**index
            downsample = nn.Sequential(nn.Conv2d(inplanes, planes * 4, 1, stride, bias=False),
                                       nn.BatchNorm2d(planes * 4))
            layers = [Bottleneck(inplanes, planes, stride, downsample)]
            layers += [Bottleneck(planes * 4, planes) for _ in range(blocks - 1)]
            setattr(trunk, f"layer{index + 1}", nn.Sequential(*layers))
            inplanes = planes * 4
    for unused in ("avgpool", "fc"):
        if hasattr(trunk, unused):
            delattr(trunk, unused)
    return trunk


class ImageBackbone(nn.Module):
    """RGB images ``[B, N, 3, H, W]`` in [0, 1] -> features ``[B, N, C, H/16, W/16]``.

    Args:
        width: ResNet-50 base width (64 = the real ResNet-50).
        out_channels: FPN channels C.
        weights: optional local torchvision ResNet-50 state-dict file (never downloaded); loaded with
            ``weights_only=True``.
    """

    stride = 16

    def __init__(self, width: int = 64, out_channels: int = 256, weights: str | Path | None = None):
        super().__init__()
        self.trunk = resnet50_trunk(width)
        if weights is not None:
            state = torch.load(weights, map_location="cpu", weights_only=True)
            state = {k: v for k, v in state.items() if not k.startswith("fc.")}
            self.trunk.load_state_dict(state)
        self.lateral4 = nn.Conv2d(width * 16, out_channels, 1)
        self.lateral5 = nn.Conv2d(width * 32, out_channels, 1)
        self.output = nn.Conv2d(out_channels, out_channels, 3, padding=1)
        self.out_channels = out_channels
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        batch, cams = images.shape[:2]
        t = self.trunk
        x = (images.flatten(0, 1) - self.mean) / self.std
        x = t.maxpool(t.relu(t.bn1(t.conv1(x))))
        c4 = t.layer3(t.layer2(t.layer1(x)))
        c5 = t.layer4(c4)
        top = F.interpolate(self.lateral5(c5), size=c4.shape[-2:], mode="bilinear", align_corners=False)
        features = self.output(self.lateral4(c4) + top)
        return features.view(batch, cams, *features.shape[1:])
