"""DAL (Detecting As Labeling) on the CenterPoint head: the camera feeds classification only.

The head reads two decoded Cartesian BEV maps stacked along channels, ``[B, 2C, ny, nx]``: first the fused
camera + LiDAR map, then the map the same fuser and decoder give with the camera BEV zeroed (LiDAR only). The class
heatmaps come from the fused half; the box regression (centre offset, height, size, yaw, velocity) from the LiDAR
half, so the box loss sends no gradient into the camera stream. Targets, losses and decoding are CenterPoint's.
"""
from __future__ import annotations

import torch

from fusion.models.fusers import conv_bn_relu
from fusion.models.heads.center_head import CenterHead


class DALHead(CenterHead):
    """:class:`CenterHead` whose heatmaps see the fused BEV and whose regression sees the LiDAR-only BEV.

    ``in_channels`` is C, the width of each of the two stacked maps; the other arguments are CenterHead's.
    """

    def __init__(self, in_channels: int, *args, **kwargs):
        super().__init__(in_channels, *args, **kwargs)
        self.regression_shared = conv_bn_relu(in_channels, self.shared[0].out_channels)

    def forward(self, bev: torch.Tensor) -> list[dict[str, torch.Tensor]]:
        """``[B, 2C, ny, nx]`` (fused, LiDAR-only) -> per task ``{"heatmap": [B, n_t, ny, nx],
        "codes": [B, 10, ny, nx]}``."""
        fused, lidar = bev.chunk(2, dim=1)
        classification, regression = self.shared(fused), self.regression_shared(lidar)
        outputs = []
        for head in self.heads:
            parts = [head[name](regression) for name in ("reg", "height", "dim", "rot")]
            parts.append(head["vel"](regression) if self.with_velocity
                         else regression.new_zeros(regression.shape[0], 2, *regression.shape[2:]))
            outputs.append({"heatmap": head["heatmap"](classification), "codes": torch.cat(parts, dim=1)})
        return outputs
