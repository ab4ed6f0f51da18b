"""Mutual-information objective of the targetless fit (Pandey et al.): LiDAR reflectance against image grey level.

The joint histogram (``BINS`` x ``BINS``) is built with linear (soft) binning, so the MI varies continuously with
the pose; it is not a sum of squares, so ``scipy.optimize.minimize`` (Nelder–Mead) maximises it over the 6-DoF
increment of ``targetless.apply``.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import minimize

from calibkit.extrinsics.edges import sample

BINS = 16
SIMPLEX = np.array([0.5 * np.pi / 180] * 3 + [0.03] * 3)   # initial simplex size: rad, metres
MAX_POINTS = 20000
# coarse to fine: Gaussian blur of the grey images (px at a 1400-px-wide image) and the free parameters (3: the
# rotation only, 6: all)
PHASES = ((6.0, 3), (2.0, 3), (2.0, 6))


@dataclass(frozen=True)
class Appearance:
    """All scan points a camera may see over F frames, and its grey images."""
    points: np.ndarray       # (K, 3) LiDAR frame
    reflectance: np.ndarray  # (K,) in [0, 1]
    frame: np.ndarray        # (K,) frame index
    grey: np.ndarray         # (F, h, w) float32 in [0, 1]


def _soft_histogram(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Joint ``(BINS, BINS)`` probability of values ``a``, ``b`` ``(K,)`` in [0, 1], linear binning."""
    position_a, position_b = np.clip(a, 0, 1) * (BINS - 1), np.clip(b, 0, 1) * (BINS - 1)
    low_a, low_b = np.minimum(position_a.astype(int), BINS - 2), np.minimum(position_b.astype(int), BINS - 2)
    fa, fb = position_a - low_a, position_b - low_b
    histogram = np.zeros((BINS, BINS))
    for da, wa in ((0, 1 - fa), (1, fa)):
        for db, wb in ((0, 1 - fb), (1, fb)):
            np.add.at(histogram, (low_a + da, low_b + db), wa * wb)
    return histogram / max(histogram.sum(), 1e-12)


def mutual_information(a: np.ndarray, b: np.ndarray) -> float:
    """MI (nats) of paired samples ``a``, ``b`` ``(K,)`` in [0, 1]."""
    joint = _soft_histogram(a, b)
    outer = joint.sum(axis=1, keepdims=True) @ joint.sum(axis=0, keepdims=True)
    nonzero = joint > 0
    return float(np.sum(joint[nonzero] * np.log(joint[nonzero] / outer[nonzero])))


def refine(pixels_of: Callable[[np.ndarray, np.ndarray], np.ndarray], appearance: Appearance) -> np.ndarray:
    """Increment ``(6,)`` (rad, m) maximising the MI, searched from zero; ``pixels_of(increment (6,), points
    (K, 3))`` gives the pixels ``(K, 2)`` (NaN where not projected) of LiDAR points under that increment."""
    stride = max(1, -(-len(appearance.points) // MAX_POINTS))
    points, reflectance = appearance.points[::stride], appearance.reflectance[::stride]
    frame = appearance.frame[::stride]

    def cost(free, scaled, grey_maps):
        trial = np.concatenate([free, scaled[len(free):]])
        grey = sample(grey_maps, frame, pixels_of(trial * SIMPLEX, points), np.nan)
        seen = np.isfinite(grey)
        return -mutual_information(reflectance[seen], grey[seen]) if seen.sum() > 100 else 0.0

    scaled = np.zeros(6)
    for blur, free in PHASES:
        grey_maps = np.stack([cv2.GaussianBlur(g, (0, 0), blur * g.shape[1] / 1400) for g in appearance.grey])
        found = minimize(cost, scaled[:free], args=(scaled, grey_maps), method="Powell",
                         options={"xtol": 0.02, "ftol": 1e-6, "maxfev": 600}).x
        scaled = np.concatenate([found, scaled[free:]])
    return scaled * SIMPLEX
