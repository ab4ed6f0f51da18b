"""ResNet-50 or ResNet-18 image backbone (torchvision) and an FPN neck fusing C4 and upsampled C5 at stride 16."""
from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn
from torchvision.models.resnet import BasicBlock, Bottleneck

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


# trunk name: (torchvision constructor, residual block, blocks per stage)
TRUNKS = {"resnet50": (torchvision.models.resnet50, Bottleneck, (3, 4, 6, 3)),
          "resnet18": (torchvision.models.resnet18, BasicBlock, (2, 2, 2, 2))}


def resnet_trunk(width: int = 64, name: str = "resnet50") -> nn.Module:
    """ResNet-50 layout (3, 4, 6, 3 bottlenecks; ``name="resnet18"``: 2, 2, 2, 2 basic blocks) with base width
    ``width``; 64 is torchvision's ``resnet50`` / ``resnet18``.

    Returned modules keep torchvision's names (``conv1, bn1, layer1..4``), so its state dicts load into width 64.
    """
    constructor, block, stages = TRUNKS[name]
    if width == 64:
        trunk = constructor(weights=None)
    else:
        trunk = nn.Module()
        trunk.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        trunk.bn1 = nn.BatchNorm2d(width)
        trunk.relu = nn.ReLU(inplace=True)
        trunk.maxpool = nn.MaxPool2d(3, 2, 1)
        inplanes = width
        for index, (blocks, stride) in enumerate(zip(stages, (1, 2, 2, 2))):
            planes = width * 2**index
            out = planes * block.expansion
            downsample = None
            if stride != 1 or inplanes != out:
                downsample = nn.Sequential(nn.Conv2d(inplanes, out, 1, stride, bias=False), nn.BatchNorm2d(out))
            layers = [block(inplanes, planes, stride, downsample)]
            layers += [block(out, planes) for _ in range(blocks - 1)]
            setattr(trunk, f"layer{index + 1}", nn.Sequential(*layers))
            inplanes = out
    for unused in ("avgpool", "fc"):
        if hasattr(trunk, unused):
            delattr(trunk, unused)
    return trunk


class ImageBackbone(nn.Module):
    """RGB images ``[B, N, 3, H, W]`` in [0, 1] -> features ``[B, N, C, H/16, W/16]``.

    Args:
        width: ResNet base width (64 = the real ResNet-50 / ResNet-18).
        out_channels: FPN channels C.
        weights: optional local torchvision state-dict file of the same trunk (never downloaded); loaded with
            ``weights_only=True``.
        trunk: ``resnet50`` or ``resnet18``.
    """

    stride = 16

    def __init__(self, width: int = 64, out_channels: int = 256, weights: str | Path | None = None,
                 trunk: str = "resnet50"):
        super().__init__()
        if trunk not in TRUNKS:
            raise ValueError(f"field 'camera.backbone': unknown image backbone {trunk!r} ({', '.join(TRUNKS)})")
        self.trunk = resnet_trunk(width, trunk)
        expansion = TRUNKS[trunk][1].expansion
        if weights is not None:
            state = torch.load(weights, map_location="cpu", weights_only=True)
            state = {k: v for k, v in state.items() if not k.startswith("fc.")}
            self.trunk.load_state_dict(state)
        self.lateral4 = nn.Conv2d(width * 4 * expansion, out_channels, 1)
        self.lateral5 = nn.Conv2d(width * 8 * expansion, out_channels, 1)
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
