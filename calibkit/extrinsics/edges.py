"""Edge features of the targetless fit: LiDAR discontinuity points and image edge distance maps.

LiDAR: a scan stored ring by ring (Velodyne/KITTI order: consecutive records are azimuth neighbours of one beam)
is split into neighbour pairs; a pair whose ranges jump gives a depth edge half-way between their bearings at the
nearer range (the silhouette the camera sees), a pair of continuous range whose reflectance jumps marks both points
as texture edges (lane markings, painted surfaces).  Pairs across lost returns are skipped: their ends rarely lie on
image edges.  Image: Canny edges of the lightly blurred grey image, outside the black border of the fisheye
circle, turned into a Euclidean distance map (pixels), capped and smoothed per stage of the fit.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DEPTH_JUMP_M = 0.5          # absolute part of the range jump that makes a depth edge
DEPTH_JUMP_RELATIVE = 0.08  # plus this fraction of the nearer range
WEIGHT_JUMP_M = 2.0         # a jump this large gets full weight
INTENSITY_JUMP = 0.25       # reflectance step (on the scan's own 0..1 scale) that makes a texture edge
INTENSITY_WEIGHT = 0.8
MIN_RANGE_M, MAX_RANGE_M = 1.5, 60.0
BORDER_PX = 4               # edges this close to the unlit border of the image are dropped


@dataclass(frozen=True)
class LidarEdges:
    points: np.ndarray   # (M, 3) LiDAR frame
    weights: np.ndarray  # (M,) in (0, 1]


def _azimuth_step(azimuth: np.ndarray) -> float:
    """Typical angular step (rad) between consecutive records of one ring."""
    step = np.abs(np.angle(np.exp(1j * np.diff(azimuth))))
    step = step[step > 0]
    return float(np.median(step)) if len(step) else 0.0


def lidar_edges(points: np.ndarray, intensity: np.ndarray) -> LidarEdges:
    """Depth and reflectance edge points of one scan ``(N, 3)``, ``(N,)`` in stored (ring) order."""
    ranges = np.linalg.norm(points, axis=1)
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    elevation = np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1]))
    step = _azimuth_step(azimuth)
    if len(points) < 3 or step == 0:
        return LidarEdges(np.zeros((0, 3)), np.zeros(0))
    gap = np.abs(np.angle(np.exp(1j * np.diff(azimuth))))
    same_ring = np.abs(np.diff(elevation)) < np.radians(1.0)
    neighbours = same_ring & (gap < 1.5 * step)
    near, far = np.minimum(ranges[:-1], ranges[1:]), np.maximum(ranges[:-1], ranges[1:])
    jump = far - near
    depth = neighbours & (jump > DEPTH_JUMP_M + DEPTH_JUMP_RELATIVE * near)
    scale = max(float(np.percentile(intensity, 99)), 1e-9)
    texture = neighbours & (jump < 0.1 + 0.02 * near) & (np.abs(np.diff(intensity)) > INTENSITY_JUMP * scale)
    # a depth edge lies between the two samples: put it half-way in bearing, at the nearer range
    pair = np.nonzero(depth)[0]
    bearing = points / np.maximum(ranges, 1e-9)[:, None]
    middle = bearing[pair] + bearing[pair + 1]
    silhouettes = middle / np.linalg.norm(middle, axis=1, keepdims=True) * near[pair, None]
    texture_index = np.unique(np.r_[np.nonzero(texture)[0], np.nonzero(texture)[0] + 1])
    chosen = np.concatenate([silhouettes, points[texture_index]])
    weight = np.concatenate([np.clip(jump[pair] / WEIGHT_JUMP_M, 0.25, 1.0),
                             np.full(len(texture_index), INTENSITY_WEIGHT)])
    distance = np.linalg.norm(chosen, axis=1)
    keep = (distance > MIN_RANGE_M) & (distance < MAX_RANGE_M)
    return LidarEdges(chosen[keep], weight[keep])


def image_edges(image: np.ndarray) -> np.ndarray:
    """Boolean edge mask ``(h, w)`` of a BGR or grey image ``(h, w[, 3])`` (Canny on a 5x5-blurred grey image)."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    grey = cv2.GaussianBlur(grey, (5, 5), 1.0)
    edges = cv2.Canny(grey, 30, 90) > 0
    unlit = (image.reshape(*image.shape[:2], -1).max(axis=2) == 0).astype(np.uint8)
    border = cv2.dilate(unlit, np.ones((2 * BORDER_PX + 1,) * 2, np.uint8)) > 0
    return edges & ~border


def distance_map(edges: np.ndarray) -> np.ndarray:
    """Euclidean distance (px) ``(h, w)`` float32 from each pixel to the nearest edge pixel of ``edges`` ``(h, w)``
    (``inf`` everywhere when there is no edge)."""
    if not edges.any():
        return np.full(edges.shape, np.inf, np.float32)
    return cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def smoothed(distance: np.ndarray, cap_px: float, blur_px: float) -> np.ndarray:
    """``distance`` ``(h, w)`` capped at ``cap_px`` and Gaussian-smoothed by ``blur_px`` (0: none)."""
    capped = np.minimum(distance, np.float32(cap_px))
    return cv2.GaussianBlur(capped, (0, 0), blur_px) if blur_px > 0 else capped


def sample(maps: np.ndarray, frame: np.ndarray, pixels: np.ndarray, outside: float) -> np.ndarray:
    """Bilinear samples ``(M,)`` of ``maps`` ``(F, h, w)``, map ``frame[i]`` at ``pixels[i]`` (u = column,
    v = row) for ``frame`` ``(M,)`` and ``pixels`` ``(M, 2)``; ``outside`` where a pixel is NaN or off the image."""
    count, height, width = maps.shape
    values = np.full(len(pixels), float(outside))
    u, v = pixels[:, 0], pixels[:, 1]
    with np.errstate(invalid="ignore"):
        inside = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
    u, v, f = u[inside], v[inside], frame[inside]
    u0 = np.minimum(u.astype(np.int64), width - 2)
    v0 = np.minimum(v.astype(np.int64), height - 2)
    du, dv = u - u0, v - v0
    flat = maps.reshape(-1)
    base = (f * height + v0) * width + u0
    values[inside] = (flat[base] * (1 - du) + flat[base + 1] * du) * (1 - dv) + \
        (flat[base + width] * (1 - du) + flat[base + width + 1] * du) * dv
    return values
