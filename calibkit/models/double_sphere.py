"""Double Sphere model (Usenko, Demmel, Cremers, 3DV 2018): parameters ``fx, fy, cx, cy, xi, alpha``.

Closed-form projection and unprojection; valid for ``z > -w2 |X|`` (projection) and, when ``alpha > 0.5``,
``r^2 < 1 / (2 alpha - 1)`` (unprojection), which admits rays beyond 90° off-axis.
"""
from __future__ import annotations

import dataclasses

from calibkit.models.base import CameraModel, in_range, positive


@dataclasses.dataclass(frozen=True)
class DoubleSphere(CameraModel):
    fx: float
    fy: float
    cx: float
    cy: float
    xi: float
    alpha: float
    width: int
    height: int

    model = "ds"

    def check(self):
        positive("fx", self.fx)
        positive("fy", self.fy)
        in_range("xi", self.xi, -1.0, 1.0)
        in_range("alpha", self.alpha, 0.0, 1.0)

    @property
    def cos_limit(self) -> float:
        """Smallest valid ``z / |X|``: ``-w2`` of the paper."""
        a, xi = self.alpha, self.xi
        w1 = a / (1 - a) if a <= 0.5 else (1 - a) / a
        return -(w1 + xi) / (2 * w1 * xi + xi * xi + 1) ** 0.5

    def _project(self, x, y, z, ops):
        a, xi = self.alpha, self.xi
        d1 = ops.sqrt(x * x + y * y + z * z)
        shifted = xi * d1 + z
        d2 = ops.sqrt(x * x + y * y + shifted * shifted)
        denominator = a * d2 + (1 - a) * shifted
        valid = (d1 > 0) & (z > self.cos_limit * d1) & (denominator > 0)
        safe = ops.where(valid, denominator, 1.0)
        return ops.stack([self.fx * x / safe + self.cx, self.fy * y / safe + self.cy]), valid

    def _unproject(self, u, v, ops):
        a, xi = self.alpha, self.xi
        mx, my = (u - self.cx) / self.fx, (v - self.cy) / self.fy
        r2 = mx * mx + my * my
        inner = 1 - (2 * a - 1) * r2
        valid = inner >= 0 if a > 0.5 else r2 >= 0
        mz = (1 - a * a * r2) / (a * ops.sqrt(ops.clip(inner, 0.0)) + 1 - a)
        discriminant = mz * mz + (1 - xi * xi) * r2
        valid = valid & (discriminant >= 0)
        factor = (mz * xi + ops.sqrt(ops.clip(discriminant, 0.0))) / (mz * mz + r2)
        rays = ops.stack([factor * mx, factor * my, factor * mz - xi])
        norm = ops.sqrt((rays * rays).sum(-1))
        rays = rays / norm[..., None]
        valid = valid & (rays[..., 2] > self.cos_limit - 1e-12)
        return rays, valid
