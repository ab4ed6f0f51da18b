"""Kannala–Brandt equidistant fisheye model (OpenCV ``cv2.fisheye``, pycolmap ``OPENCV_FISHEYE``).

``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`` with ``theta`` the angle off the
optical axis, pixel ``= (fx theta_d x / r + cx, fy theta_d y / r + cy)``.  The angle is taken as
``atan2(r, z)``, so rays beyond 90° project correctly (OpenCV's ``atan(r / z)`` mirrors them); valid up to the
smaller of 180° and the angle where ``theta_d`` stops increasing.
"""
from __future__ import annotations

import dataclasses
import math
from functools import cached_property

from calibkit.models.base import CameraModel, positive
from calibkit.models.inversion import MonotoneInverse, monotone_limit, odd_polynomial


@dataclasses.dataclass(frozen=True)
class KannalaBrandt(CameraModel):
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float
    k2: float
    k3: float
    k4: float
    width: int
    height: int

    model = "kb"

    def check(self):
        positive("fx", self.fx)
        positive("fy", self.fy)

    @cached_property
    def _polynomial(self):
        return odd_polynomial((self.k1, self.k2, self.k3, self.k4))

    @cached_property
    def theta_max(self) -> float:
        """Largest off-axis angle (radians) the model represents one-to-one."""
        return monotone_limit(self._polynomial[1], math.pi)

    @cached_property
    def _inverse(self) -> MonotoneInverse:
        return MonotoneInverse(*self._polynomial, self.theta_max)

    def _project(self, x, y, z, ops):
        r = ops.sqrt(x * x + y * y)
        theta = ops.atan2(r, z)
        valid = (theta <= self.theta_max) & ((r > 0) | (z > 0))
        theta_d = self._polynomial[0](theta, ops)
        safe_r = ops.where(r > 0, r, 1.0)
        scale = ops.where(r > 0, theta_d / safe_r, 0.0)
        return ops.stack([self.fx * scale * x + self.cx, self.fy * scale * y + self.cy]), valid

    def _unproject(self, u, v, ops):
        mx, my = (u - self.cx) / self.fx, (v - self.cy) / self.fy
        theta_d = ops.sqrt(mx * mx + my * my)
        theta, valid = self._inverse(theta_d, ops)
        safe = ops.where(theta_d > 0, theta_d, 1.0)
        scale = ops.where(theta_d > 0, ops.sin(theta) / safe, 1.0)
        return ops.stack([scale * mx, scale * my, ops.cos(theta)]), valid
