"""Extended Unified Camera Model (EUCM, Khomutenko et al.): parameters ``fx, fy, cx, cy, alpha, beta``.

Closed-form projection and unprojection; valid for ``z > -w sqrt(beta (x^2 + y^2) + z^2)`` with ``w`` as in the
Double Sphere paper and,
when ``alpha > 0.5``, ``r^2 < 1 / (beta (2 alpha - 1))``; rays beyond 90° are represented where valid.
"""
from __future__ import annotations

import dataclasses

from calibkit.models.base import CameraModel, in_range, positive


@dataclasses.dataclass(frozen=True)
class EUCM(CameraModel):
    fx: float
    fy: float
    cx: float
    cy: float
    alpha: float
    beta: float
    width: int
    height: int

    model = "eucm"

    def check(self):
        positive("fx", self.fx)
        positive("fy", self.fy)
        in_range("alpha", self.alpha, 0.0, 1.0)
        positive("beta", self.beta)

    def _in_domain(self, x, y, z, ops):
        """``z > -w d`` with ``d = sqrt(beta (x^2 + y^2) + z^2)`` and ``w`` as ``w1`` of the Double Sphere paper."""
        a, b = self.alpha, self.beta
        w = a / (1 - a) if a <= 0.5 else (1 - a) / a
        return z > -w * ops.sqrt(b * (x * x + y * y) + z * z)

    def _project(self, x, y, z, ops):
        a, b = self.alpha, self.beta
        d = ops.sqrt(b * (x * x + y * y) + z * z)
        denominator = a * d + (1 - a) * z
        valid = (d > 0) & (denominator > 0) & self._in_domain(x, y, z, ops)
        safe = ops.where(valid, denominator, 1.0)
        return ops.stack([self.fx * x / safe + self.cx, self.fy * y / safe + self.cy]), valid

    def _unproject(self, u, v, ops):
        a, b = self.alpha, self.beta
        mx, my = (u - self.cx) / self.fx, (v - self.cy) / self.fy
        r2 = mx * mx + my * my
        inner = 1 - (2 * a - 1) * b * r2
        valid = inner >= 0 if a > 0.5 else r2 >= 0
        mz = (1 - b * a * a * r2) / (a * ops.sqrt(ops.clip(inner, 0.0)) + (1 - a))
        rays = ops.stack([mx, my, mz])
        norm = ops.sqrt((rays * rays).sum(-1))
        rays = rays / norm[..., None]
        valid = valid & self._in_domain(rays[..., 0], rays[..., 1], rays[..., 2] + 1e-12, ops)
        return rays, valid
