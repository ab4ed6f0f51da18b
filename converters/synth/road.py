"""Road centreline and cross-section of the simulated street.

The centreline is a smooth planar curve in the local world frame (x east, y north, z up, ground at z = 0),
parameterised by arc length s.  Lateral offsets are measured to the LEFT of the direction of increasing s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Cross-section (metres, lateral offsets from the centreline; the layout is mirrored on the right side).
LANE_WIDTH = 3.25            # one driving lane per direction
BIKE_LANE_WIDTH = 1.5
PARKING_WIDTH = 2.2
ROAD_HALF_WIDTH = LANE_WIDTH + BIKE_LANE_WIDTH + PARKING_WIDTH
SIDEWALK_WIDTH = 3.2
SIDEWALK_HEIGHT = 0.14       # kerb height
BUILDING_SETBACK = 1.5       # gap between sidewalk and facades (minimum)
LANE_CENTRE = LANE_WIDTH / 2
BIKE_LANE_CENTRE = LANE_WIDTH + BIKE_LANE_WIDTH / 2
PARKING_CENTRE = LANE_WIDTH + BIKE_LANE_WIDTH + PARKING_WIDTH / 2
SIDEWALK_INNER = ROAD_HALF_WIDTH
SIDEWALK_OUTER = ROAD_HALF_WIDTH + SIDEWALK_WIDTH
MIN_CURVE_RADIUS = 70.0
SAMPLE_STEP = 1.0            # metres between stored centreline samples


@dataclass(frozen=True)
class Road:
    """Sampled centreline: arc length ``s (N,)``, points ``xy (N, 2)``, heading ``(N,)``."""

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def frame_at(self, s):
        """Point ``(..., 2)``, heading ``(...)`` and left normal ``(..., 2)`` at arc lengths ``s (...)``."""
        s = np.clip(np.asarray(s, dtype=np.float64), self.s[0], self.s[-1])
        # Heading is unwrapped along the road, so linear interpolation is smooth.
        heading = np.interp(s, self.s, self.heading)
        point = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1)
        normal = np.stack([-np.sin(heading), np.cos(heading)], -1)
        return point, heading, normal

    def place(self, s, lateral):
        """World xy ``(..., 2)`` and heading ``(...)`` of the point at arc length ``s`` and lateral offset."""
        point, heading, normal = self.frame_at(s)
        return point + np.asarray(lateral, dtype=np.float64)[..., None] * normal, heading


def generate_road(rng: np.random.Generator, length: float) -> Road:
    """A road of the given length whose curvature is a sum of slow sinusoids (|curvature| <= 1/MIN_CURVE_RADIUS)."""
    n_terms = 3
    wavenumbers = rng.uniform(2 * np.pi / 600.0, 2 * np.pi / 150.0, n_terms)
    phases = rng.uniform(0, 2 * np.pi, n_terms)
    weights = rng.dirichlet(np.ones(n_terms)) * rng.uniform(0.3, 1.0) / MIN_CURVE_RADIUS
    s = np.arange(0.0, length + SAMPLE_STEP, SAMPLE_STEP)
    # Heading = integral of the curvature sum, in closed form.
    heading0 = rng.uniform(-np.pi, np.pi)
    heading = heading0 + np.sum(weights / wavenumbers * (np.cos(phases) - np.cos(wavenumbers * s[:, None] + phases)), -1)
    direction = np.stack([np.cos(heading), np.sin(heading)], -1)
    steps = 0.5 * (direction[1:] + direction[:-1]) * np.diff(s)[:, None]
    xy = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, 0)], 0)
    return Road(s=s, xy=xy, heading=heading)
