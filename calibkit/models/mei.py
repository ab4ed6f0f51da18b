"""Mei & Rives unified (MEI) omnidirectional model, as used by KITTI-360's fisheyes and OpenCV ``omnidir``.

Parameters: mirror ``xi``; radial ``k1, k2``; tangential ``p1, p2`` (applied only when ``tangential`` is True:
the official KITTI-360 projection and GA-HF's unprojection are radial-only, OpenCV omnidir uses all four);
generalised focal lengths ``gamma1, gamma2``; principal point ``u0, v0``; Mei's skew ``skew`` (OpenCV's K[0, 1]
equals ``gamma1 * skew``).

Valid domain: rays with ``z / |X| > -w`` where ``w = xi`` for ``xi <= 1`` and ``1 / xi`` otherwise (rays beyond
90° off-axis are valid when ``xi > 1`` allows them), inside the region where the radial distortion increases.
"""
from __future__ import annotations

import dataclasses
from functools import cached_property

from calibkit.models.base import CameraModel, non_negative, positive
from calibkit.models.radtan import RadTan


@dataclasses.dataclass(frozen=True)
class MEI(CameraModel):
    xi: float
    k1: float
    k2: float
    p1: float
    p2: float
    gamma1: float
    gamma2: float
    u0: float
    v0: float
    width: int
    height: int
    tangential: bool = True
    skew: float = 0.0

    model = "mei"

    def check(self):
        positive("gamma1", self.gamma1)
        positive("gamma2", self.gamma2)
        non_negative("xi", self.xi)

    @cached_property
    def _distortion(self) -> RadTan:
        p1, p2 = (self.p1, self.p2) if self.tangential else (0.0, 0.0)
        lift_limit = (1.0 / (self.xi * self.xi - 1.0)) ** 0.5 if self.xi > 1 else 1e3
        return RadTan((self.k1, self.k2), p1, p2, r_limit=lift_limit)

    @property
    def cos_limit(self) -> float:
        """Smallest valid ``z / |X|`` (the cosine of the largest off-axis angle the model represents)."""
        return -(1.0 / self.xi if self.xi > 1 else self.xi)

    def _project(self, x, y, z, ops):
        norm = ops.sqrt(x * x + y * y + z * z)
        safe_norm = ops.where(norm > 0, norm, 1.0)
        zs = z / safe_norm
        valid = (norm > 0) & (zs > self.cos_limit)
        denominator = ops.where(valid, zs + self.xi, 1.0)
        mx, my = x / safe_norm / denominator, y / safe_norm / denominator
        valid = valid & self._distortion.monotone(mx * mx + my * my)
        dx, dy = self._distortion.distort(mx, my)
        u = self.gamma1 * (dx + self.skew * dy) + self.u0
        v = self.gamma2 * dy + self.v0
        return ops.stack([u, v]), valid

    def _unproject(self, u, v, ops):
        dy = (v - self.v0) / self.gamma2
        dx = (u - self.u0) / self.gamma1 - self.skew * dy
        mx, my, valid = self._distortion.undistort(dx, dy, ops)
        r2 = mx * mx + my * my
        discriminant = 1.0 + (1.0 - self.xi * self.xi) * r2
        valid = valid & (discriminant >= 0)
        factor = (self.xi + ops.sqrt(ops.clip(discriminant, 0.0))) / (r2 + 1.0)
        z = factor - self.xi  # the lifted point lies on the unit sphere
        valid = valid & (z >= self.cos_limit - 1e-12)
        return ops.stack([factor * mx, factor * my, z]), valid

