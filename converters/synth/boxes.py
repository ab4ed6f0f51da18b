"""Annotated boxes of the world's actors, and point-in-box counts.

A box is (centre (3,), size (3,) = (l, w, h), yaw) in a z-up frame; l is along the heading.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from converters.synth.catalogue import KittiPart
from converters.synth.geometry import wrap_angle


@dataclass(frozen=True)
class Box:
    actor: int
    label: str
    centre: np.ndarray     # (3,)
    size: np.ndarray       # (3,) l, w, h
    yaw: float
    velocity: np.ndarray   # (3,)


def part_box(centre, size, part: KittiPart):
    """Centre and size of a KITTI-360 part box of an object box."""
    length, width, height = size
    bottom = centre[2] - height / 2
    z0, z1 = bottom + part.z_from * height, bottom + part.z_to * height
    return np.array([centre[0], centre[1], (z0 + z1) / 2]), np.array([length * part.length_fraction, width, z1 - z0])


def transform_box(pose, centre, yaw):
    """Centre and yaw of a z-up box expressed in another z-up frame, ``pose`` = T_new_old (rotation about z)."""
    new_centre = pose[:3, :3] @ centre + pose[:3, 3]
    return new_centre, float(wrap_angle(yaw + np.arctan2(pose[1, 0], pose[0, 0])))


def points_in_boxes(points, centres, sizes, yaws) -> np.ndarray:
    """Number of ``points (N, 3)`` inside each box ``centres (B, 3)``, ``sizes (B, 3)``, ``yaws (B,)``."""
    points = np.asarray(points, dtype=np.float64)
    counts = np.zeros(len(centres), dtype=np.int64)
    if len(centres) == 0 or len(points) == 0:
        return counts
    # Candidates: the points within each box's circumscribed sphere.
    candidates = cKDTree(points).query_ball_point(np.asarray(centres, dtype=np.float64),
                                                  0.5 * np.linalg.norm(sizes, axis=1))
    for i, (centre, size, yaw, near) in enumerate(zip(centres, sizes, yaws, candidates)):
        if not near:
            continue
        offset = points[near] - centre
        c, s = np.cos(yaw), np.sin(yaw)
        local = np.stack([c * offset[:, 0] + s * offset[:, 1], -s * offset[:, 0] + c * offset[:, 1], offset[:, 2]], 1)
        counts[i] = int(np.all(np.abs(local) <= np.asarray(size) / 2, axis=1).sum())
    return counts
