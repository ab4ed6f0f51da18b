"""Radial-tangential (Brown–Conrady) distortion of normalised coordinates, shared by MEI and pinhole.

``distort`` maps undistorted ``(mx, my)`` to distorted ``(dx, dy)``; ``undistort`` inverts it by Newton-Raphson:
first the radial part alone (1-D, see ``inversion``), then a 2-D Newton iteration with the analytic Jacobian
when tangential terms are present.
"""
from __future__ import annotations

import numpy as np

from calibkit.models.inversion import MonotoneInverse, monotone_limit, odd_polynomial


class RadTan:
    """Distortion with radial coefficients ``radial = (k1, k2[, k3])`` and tangential ``(p1, p2)``."""

    def __init__(self, radial, p1: float = 0.0, p2: float = 0.0, r_limit: float = 1e3):
        self.radial = tuple(float(k) for k in radial)
        self.p1, self.p2 = float(p1), float(p2)
        self.function, self.derivative = odd_polynomial(self.radial)
        self.r_end = monotone_limit(self.derivative, r_limit)
        if self.tangential:
            self.r_end = self._fold_radius()
        self._inverse = None

    @property
    def tangential(self) -> bool:
        return self.p1 != 0.0 or self.p2 != 0.0

    def _fold_radius(self, radii: int = 4000, azimuths: int = 720) -> float:
        """Largest radius inside which the 2-D mapping keeps a positive Jacobian at every azimuth (so that the
        distorted image does not fold over and undistortion is unique)."""
        radius = np.linspace(0.0, self.r_end, radii)[:, None]
        azimuth = np.linspace(0.0, 2 * np.pi, azimuths, endpoint=False)[None, :]
        j11, j12, j21, j22 = self._jacobian(radius * np.cos(azimuth), radius * np.sin(azimuth))
        folded = np.nonzero(np.any(j11 * j22 - j12 * j21 <= 0, axis=1))[0]
        return float(radius[folded[0] - 1, 0]) if folded.size else self.r_end

    def radial_factor(self, r2):
        acc = 0.0
        for k in reversed(self.radial):
            acc = (acc + k) * r2
        return 1.0 + acc

    def monotone(self, r2):
        """True inside the invertible region (radial mapping increasing, no fold)."""
        return (r2 <= self.r_end * self.r_end) & (self.derivative(r2 ** 0.5, None) > 0)

    def distort(self, mx, my):
        r2 = mx * mx + my * my
        factor = self.radial_factor(r2)
        p1, p2 = self.p1, self.p2
        dx = mx * factor + 2.0 * p1 * mx * my + p2 * (r2 + 2.0 * mx * mx)
        dy = my * factor + p1 * (r2 + 2.0 * my * my) + 2.0 * p2 * mx * my
        return dx, dy

    def _jacobian(self, mx, my):
        r2 = mx * mx + my * my
        factor = self.radial_factor(r2)
        dfactor = 0.0  # d factor / d r2
        for power, k in reversed(list(enumerate(self.radial, start=1))):
            dfactor = dfactor * r2 + power * k
        p1, p2 = self.p1, self.p2
        j11 = factor + 2.0 * mx * mx * dfactor + 2.0 * p1 * my + 6.0 * p2 * mx
        j12 = 2.0 * mx * my * dfactor + 2.0 * p1 * mx + 2.0 * p2 * my
        j21 = 2.0 * mx * my * dfactor + 2.0 * p1 * mx + 2.0 * p2 * my
        j22 = factor + 2.0 * my * my * dfactor + 6.0 * p1 * my + 2.0 * p2 * mx
        return j11, j12, j21, j22

    def undistort(self, dx, dy, ops, max_iterations: int = 30):
        """``(mx, my, valid)`` for distorted normalised coordinates of any shape."""
        if self._inverse is None:
            self._inverse = MonotoneInverse(self.function, self.derivative, self.r_end)
        rd = ops.sqrt(dx * dx + dy * dy)
        r, valid = self._inverse(rd, ops)
        safe_rd = ops.where(rd > 0, rd, 1.0)
        scale = ops.where(rd > 0, r / safe_rd, 1.0)  # the mapping has slope 1 at the centre
        mx, my = dx * scale, dy * scale
        if not self.tangential:
            return mx, my, valid
        done = 0.1 * ops.eps(dx) ** 0.5  # the error after a step of size s is about s^2
        converged_below = ops.eps(dx) ** 0.5
        for _ in range(max_iterations):
            ex, ey = self.distort(mx, my)
            ex, ey = ex - dx, ey - dy
            j11, j12, j21, j22 = self._jacobian(mx, my)
            det = j11 * j22 - j12 * j21
            safe_det = ops.where(ops.abs(det) > 1e-300, det, 1.0)
            step_x = (j22 * ex - j12 * ey) / safe_det
            step_y = (j11 * ey - j21 * ex) / safe_det
            mx, my = mx - step_x, my - step_y
            step = ops.abs(step_x) + ops.abs(step_y)
            inside = ops.to_numpy(self.monotone(mx * mx + my * my))  # points outside the domain may not converge
            largest = float(np.nanmax(np.where(inside, ops.to_numpy(step), 0.0), initial=0.0))
            if largest <= done:
                break
        valid = (step <= converged_below) & (det > 0) & self.monotone(mx * mx + my * my)
        return mx, my, valid
