"""Angular sectors and range bands (docs/metrics.md §15): subsets of boxes evaluated on their own."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from eval.errors import EvalInputError

_SECTOR_NAMES = {
    4: ("Front", "Left", "Back", "Right"),
    8: ("Front", "Front-Left", "Left", "Back-Left", "Back", "Back-Right", "Right", "Front-Right"),
}


@dataclasses.dataclass(frozen=True)
class Sectors:
    """K sectors by centre azimuth in the ego frame (0° = forward, +90° = left): half-open [b_k, b_{k+1}) with
    ``bounds_deg`` increasing and spanning exactly 360°."""

    bounds_deg: tuple[float, ...] = (-45.0, 45.0, 135.0, 225.0, 315.0)
    names: tuple[str, ...] = _SECTOR_NAMES[4]

    def __post_init__(self):
        bounds = self.bounds_deg
        if len(bounds) < 2 or len(self.names) != len(bounds) - 1:
            raise EvalInputError("sectors need K+1 bounds and K names")
        if any(b >= a for b, a in zip(bounds, bounds[1:])) or not math.isclose(bounds[-1] - bounds[0], 360.0):
            raise EvalInputError(f"sector bounds must increase and span 360 degrees, got {list(bounds)}")

    @classmethod
    def uniform(cls, count: int) -> "Sectors":
        """``count`` equal sectors, the first centred straight ahead."""
        if count < 1:
            raise EvalInputError("the number of sectors must be >= 1")
        width = 360.0 / count
        bounds = tuple(-width / 2 + k * width for k in range(count + 1))
        names = _SECTOR_NAMES.get(count, tuple(f"sector{k}" for k in range(count)))
        return cls(bounds_deg=bounds, names=names)

    def assign(self, ego_xy: np.ndarray) -> np.ndarray:
        """Sector index (N,) of ego-frame centres (N, 2); φ = atan2(y, x) is shifted into [b_0, b_0 + 360°)."""
        azimuth = np.degrees(np.arctan2(ego_xy[:, 1], ego_xy[:, 0]))
        low, high = self.bounds_deg[0], self.bounds_deg[0] + 360.0
        while np.any(azimuth < low):
            azimuth = np.where(azimuth < low, azimuth + 360.0, azimuth)
        while np.any(azimuth >= high):
            azimuth = np.where(azimuth >= high, azimuth - 360.0, azimuth)
        index = np.searchsorted(np.asarray(self.bounds_deg), azimuth, side="right") - 1
        return np.clip(index, 0, len(self.names) - 1)

    def to_dict(self) -> dict:
        return {"frame": "ego (x forward, y left, z up)", "quantity": "centre azimuth atan2(y, x) in degrees",
                "intervals": {n: [lo, hi] for n, lo, hi in zip(self.names, self.bounds_deg, self.bounds_deg[1:])},
                "closed": "lower bound included, upper excluded"}


@dataclasses.dataclass(frozen=True)
class RangeBands:
    """Bands of the devkit's ego distance (m), half-open [b_k, b_{k+1}); the last bound may be ``inf``."""

    bounds_m: tuple[float, ...] = (0.0, 20.0, 40.0, math.inf)

    def __post_init__(self):
        if len(self.bounds_m) < 2 or not all(b < a for b, a in zip(self.bounds_m, self.bounds_m[1:])):
            raise EvalInputError(f"range band bounds must increase, got {list(self.bounds_m)}")

    @property
    def names(self) -> tuple[str, ...]:
        def text(value: float) -> str:
            return "inf" if math.isinf(value) else f"{value:g}"
        return tuple(f"[{text(lo)}, {text(hi)}) m" for lo, hi in zip(self.bounds_m, self.bounds_m[1:]))

    def assign(self, distance: np.ndarray) -> np.ndarray:
        """Band index (N,) of distances (N,), −1 outside every band."""
        index = np.searchsorted(np.asarray(self.bounds_m), distance, side="right") - 1
        return np.where((index >= 0) & (index < len(self.bounds_m) - 1), index, -1)

    def to_dict(self) -> dict:
        return {"quantity": "devkit ego distance sqrt(dx^2 + dy^2) to the ego translation, metres",
                "intervals": {n: [lo, None if math.isinf(hi) else hi]
                              for n, lo, hi in zip(self.names, self.bounds_m, self.bounds_m[1:])},
                "closed": "lower bound included, upper excluded"}
