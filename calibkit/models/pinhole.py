"""Pinhole camera with OpenCV's radial-tangential distortion ``(k1, k2, p1, p2, k3)``.

Valid for points in front of the camera (``z > 0``) inside the region where the distortion is invertible.
"""
from __future__ import annotations

import dataclasses
from functools import cached_property

from calibkit.models.base import CameraModel, positive
from calibkit.models.radtan import RadTan


@dataclasses.dataclass(frozen=True)
class Pinhole(CameraModel):
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    model = "pinhole"

    def check(self):
        positive("fx", self.fx)
        positive("fy", self.fy)

    @cached_property
    def _distortion(self) -> RadTan:
        return RadTan((self.k1, self.k2, self.k3), self.p1, self.p2)

    @property
    def matrix(self):
        """The 3x3 intrinsic matrix K as nested lists."""
        return [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]

    def _project(self, x, y, z, ops):
        valid = z > 0
        safe_z = ops.where(valid, z, 1.0)
        mx, my = x / safe_z, y / safe_z
        valid = valid & self._distortion.monotone(mx * mx + my * my)
        dx, dy = self._distortion.distort(mx, my)
        return ops.stack([self.fx * dx + self.cx, self.fy * dy + self.cy]), valid

    def _unproject(self, u, v, ops):
        dx, dy = (u - self.cx) / self.fx, (v - self.cy) / self.fy
        mx, my, valid = self._distortion.undistort(dx, dy, ops)
        rays = ops.stack([mx, my, ops.ones_like(mx)])
        return rays / ops.sqrt((rays * rays).sum(-1))[..., None], valid
