"""Inversion of monotone scalar lens functions (radial distortion, OCam incidence angle) by Newton-Raphson.

A dense table of the function gives each element a starting point within about 1e-8 of the root; Newton steps
then reach machine precision in two or three iterations, so whole images invert in a few vectorised passes.
"""
from __future__ import annotations

import numpy as np

from calibkit.backend import _NUMPY

TABLE_SAMPLES = 4097


def monotone_limit(derivative, x_limit: float, samples: int = 100_001) -> float:
    """Largest ``x`` in ``[0, x_limit]`` up to which ``derivative(x, numpy_ops) > 0`` holds (first sign change)."""
    xs = np.linspace(0.0, x_limit, samples)
    bad = np.nonzero(~(derivative(xs, _NUMPY) > 0))[0]
    if bad.size == 0:
        return float(x_limit)
    if bad[0] == 0:
        return 0.0
    low, high = xs[bad[0] - 1], xs[bad[0]]
    for _ in range(60):  # bisection to full precision on the sign change
        mid = 0.5 * (low + high)
        if derivative(np.array(mid), _NUMPY) > 0:
            low = mid
        else:
            high = mid
    return float(low)


class MonotoneInverse:
    """Solves ``function(x) = target`` for ``x`` in ``[0, x_end]`` where ``function`` increases strictly.

    ``function(x, ops)`` and ``derivative(x, ops)`` must use plain arithmetic or ``ops`` so that they run on numpy
    arrays and torch tensors alike.  ``x_end`` must lie inside the monotone range.
    """

    def __init__(self, function, derivative, x_end: float):
        self.function = function
        self.derivative = derivative
        self.x_end = float(x_end)
        self.x_table = np.linspace(0.0, self.x_end, TABLE_SAMPLES)
        self.y_table = function(self.x_table, _NUMPY)
        self.y_end = float(self.y_table[-1])

    def __call__(self, target, ops, max_iterations: int = 12):
        """``(x, valid)`` for ``target`` of any shape; valid where ``0 <= target <= function(x_end)`` and Newton
        converged (last step below ``sqrt(eps)`` of the input's dtype, relative to the range)."""
        scale = max(1.0, self.x_end)
        # after a step of size s the error is about s^2 (quadratic convergence): stop once s <= sqrt(eps) / 10
        done = 0.1 * ops.eps(target) ** 0.5 * scale
        converged_below = ops.eps(target) ** 0.5 * scale
        target_values = ops.to_numpy(target).astype(np.float64)
        in_range = (target_values >= 0) & (target_values <= self.y_end * (1 + 1e-12))
        x = ops.asarray(np.interp(target_values, self.y_table, self.x_table), like=target)
        converged = np.zeros(target_values.shape, dtype=bool)
        for _ in range(max_iterations):
            step = (self.function(x, ops) - target) / self.derivative(x, ops)
            x = ops.clip(x - step, 0.0, self.x_end)
            step_size = np.abs(ops.to_numpy(step))
            converged = step_size <= converged_below
            if float(np.max(step_size, where=in_range, initial=0.0)) <= done:
                break
        valid = ops.mask_from_numpy(in_range & converged, like=target)
        return x, valid


def odd_polynomial(coefficients):
    """``f(r) = r (1 + c1 r^2 + c2 r^4 + ...)`` and its derivative, for radial distortion-type functions."""
    coefficients = tuple(float(c) for c in coefficients)

    def function(r, ops):
        r2 = r * r
        acc = 0.0
        for c in reversed(coefficients):
            acc = (acc + c) * r2
        return r * (1.0 + acc)

    def derivative(r, ops):
        r2 = r * r
        acc = 0.0
        for power, c in reversed(list(enumerate(coefficients, start=1))):
            acc = (acc + (2 * power + 1) * c) * r2
        return 1.0 + acc

    return function, derivative
