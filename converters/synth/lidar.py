"""Spinning-LiDAR simulation by ray casting: scan patterns, range noise, dropouts and intensity.

Sensor frame: x forward, y left, z up.  A scan sees the world as it is at the frame time; the sensor either stays
at one pose (a motion-compensated snapshot) or moves during the sweep (per-column poses: ego-motion distortion).
Column c of a pattern fires at encoder azimuth ``pi - 2 pi c / C`` (starting behind the sensor and turning
clockwise seen from above, as Velodyne and Ouster sensors spin); beam b adds its own azimuth offset.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from converters.synth.geometry import rotate_vectors, transform_points
from converters.synth.raycast import Caster
from converters.synth.textures import lidar_response


@dataclass(frozen=True)
class ScanPattern:
    name: str
    elevation_deg: np.ndarray        # (B,) beam elevation angles, top beam first
    azimuth_offset_deg: np.ndarray   # (B,) per-beam azimuth offsets (Ouster convention: subtracted)
    columns: int
    min_range: float
    max_range: float
    range_noise_std: float           # metres
    dropout: float                   # base probability of a lost return
    beam_origin_offset: float = 0.0  # metres from the sensor axis to the beam origin (Ouster)
    scan_period: float = 0.1         # seconds per revolution

    @property
    def beams(self) -> int:
        return len(self.elevation_deg)

    def encoder_azimuth(self) -> np.ndarray:
        """Encoder azimuth ``(C,)`` in radians of each column."""
        return np.pi - 2 * np.pi * np.arange(self.columns) / self.columns

    def beam_geometry(self):
        """Beam origins ``(B, C, 3)`` and unit directions ``(B, C, 3)`` in the sensor frame."""
        encoder = self.encoder_azimuth()[None, :]
        azimuth = encoder - np.radians(self.azimuth_offset_deg)[:, None]
        elevation = np.radians(self.elevation_deg)[:, None]
        directions = np.stack(np.broadcast_arrays(np.cos(elevation) * np.cos(azimuth),
                                                  np.cos(elevation) * np.sin(azimuth),
                                                  np.sin(elevation) + 0 * azimuth), -1)
        origins = self.beam_origin_offset * np.stack(np.broadcast_arrays(
            np.cos(encoder), np.sin(encoder), 0 * encoder), -1) * np.ones((self.beams, 1, 1))
        return origins, directions


def hdl64e_pattern(scale: float = 1.0) -> ScanPattern:
    """Velodyne HDL-64E S2 (KITTI-360): 64 beams from +2.0 deg to -24.33 deg in two blocks (1/3 deg and 1/2 deg
    spacing), 1.33 M points/s at 10 Hz -> 2083 columns at scale 1."""
    elevation = np.concatenate([np.linspace(2.0, -8.333, 32), np.linspace(-8.833, -24.333, 32)])
    return ScanPattern("HDL-64E", elevation, np.zeros(64), max(64, int(round(2083 * scale))), 0.9, 120.0, 0.02, 0.01)


# Ouster OS1-128 nominal beam layout [inferred: uniform 45 deg vertical field of view of the OS1 "uniform" beam
# configuration; Dur360BEV's own os1.json values are not public].  The four beam columns of the sensor are
# 16 encoder columns (at 2048 columns/frame) apart: pixel_shift_by_row = 48, 32, 16, 0 repeating.
OS1_ALTITUDE_TOP_DEG, OS1_ALTITUDE_BOTTOM_DEG = 22.5, -22.5
OS1_PIXEL_SHIFT_2048 = (48, 32, 16, 0)
OS1_BEAM_ORIGIN_MM = 15.806
OS1_MODES = (512, 1024, 2048)


def os1_128_pattern(scale: float = 1.0) -> ScanPattern:
    """Ouster OS1-128 (Dur360BEV); columns = the Ouster mode (512, 1024, 2048) nearest to 2048 * scale."""
    columns = min(OS1_MODES, key=lambda mode: abs(mode - 2048 * scale))
    shift = np.tile(np.array(OS1_PIXEL_SHIFT_2048) * columns // 2048, 32)
    # Destaggering aligns columns only if offset_r = shift_r * 360 / C + const (see module docstring).
    azimuth = shift * 360.0 / columns
    azimuth = azimuth - azimuth.mean()
    elevation = np.linspace(OS1_ALTITUDE_TOP_DEG, OS1_ALTITUDE_BOTTOM_DEG, 128)
    return ScanPattern("OS1-128", elevation, azimuth, columns, 0.3, 120.0, 0.03, 0.01, OS1_BEAM_ORIGIN_MM / 1000.0)


def os1_pixel_shift(pattern: ScanPattern) -> np.ndarray:
    """pixel_shift_by_row ``(128,)`` of an OS1-128 pattern (inverse of its azimuth offsets)."""
    shift = np.round((pattern.azimuth_offset_deg - pattern.azimuth_offset_deg.min()) * pattern.columns / 360.0)
    return shift.astype(int)


def os1_metadata(pattern: ScanPattern) -> str:
    """metadata/os1.json text for an OS1-128 pattern (Ouster sensor-metadata schema, as in Dur360BEV)."""
    meta = {
        "beam_altitude_angles": [round(float(a), 4) for a in pattern.elevation_deg],
        "beam_azimuth_angles": [round(float(a), 4) for a in pattern.azimuth_offset_deg],
        "data_format": {"column_window": [0, pattern.columns - 1], "columns_per_frame": pattern.columns,
                        "columns_per_packet": 16, "pixel_shift_by_row": [int(s) for s in os1_pixel_shift(pattern)],
                        "pixels_per_column": pattern.beams},
        "imu_to_sensor_transform": [1, 0, 0, 6.253, 0, 1, 0, -11.775, 0, 0, 1, 7.645, 0, 0, 0, 1],
        "json_calibration_version": 3,
        "lidar_mode": f"{pattern.columns}x10",
        "lidar_origin_to_beam_origin_mm": OS1_BEAM_ORIGIN_MM,
        # The simulated points are stored in the frame of this transform's target (identity: lidar = sensor frame).
        "lidar_to_sensor_transform": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
        "prod_line": "OS-1-128",
        "status": "RUNNING",
    }
    return json.dumps(meta, indent=4) + "\n"


def carla_lidar_pattern(scale: float = 1.0) -> ScanPattern:
    """CARLA ray-cast LiDAR as used for Fisheye3DOD [inferred: 64 channels, +10 to -30 deg, 10 Hz; the dataset's
    sensor settings are not public]."""
    return ScanPattern("CARLA-64", np.linspace(10.0, -30.0, 64), np.zeros(64), max(64, int(round(1800 * scale))),
                       0.5, 100.0, 0.01, 0.005)


@dataclass(frozen=True)
class Scan:
    """Organised scan ``(B, C)`` in the sensor frame; ``valid`` marks returns."""

    points: np.ndarray          # (B, C, 3) float64, zeros where invalid
    range: np.ndarray           # (B, C) metres from the sensor origin (0 where invalid)
    reflectivity: np.ndarray    # (B, C) in [0, 1]
    incidence_cos: np.ndarray   # (B, C)
    valid: np.ndarray           # (B, C) bool
    owner: np.ndarray           # (B, C) int32 triangle owner (actor index, or negative), -3 where invalid
    material: np.ndarray        # (B, C) int16 material index of the surface hit (meaningful where valid)
    true_points: np.ndarray     # (B, C, 3) noise-free hit points (sensor frame)
    time: np.ndarray            # (C,) seconds after the start of the sweep


NO_RETURN = -3


def simulate_scan(caster: Caster, pose_scene_sensor: np.ndarray, pattern: ScanPattern,
                  rng: np.random.Generator) -> Scan:
    """Cast the pattern from ``pose_scene_sensor`` (4x4, sensor -> scene frame; or ``(C, 4, 4)``, the sensor pose
    at each column's firing time: a rolling scan whose points stay in the sensor frame of their own firing time,
    i.e. with ego-motion distortion) and apply noise and dropouts."""
    origins_s, directions_s = pattern.beam_geometry()
    shape = directions_s.shape[:2]
    poses = np.broadcast_to(np.asarray(pose_scene_sensor, np.float64), (pattern.columns, 4, 4))[None]
    origins = transform_points(poses, origins_s).reshape(-1, 3)
    directions = rotate_vectors(poses, directions_s).reshape(-1, 3)
    hits = caster.cast(origins, directions)
    scene = caster.scene
    tri = np.maximum(hits.triangle, 0)
    material = scene.material[tri]
    reflectivity, dropout = lidar_response(material, hits.hit, lambda rows: caster.interpolate_uv(hits, rows),
                                           hits.normal[:, 2])
    cos_incidence = np.abs(np.sum(hits.normal * directions, -1))
    hit_distance = np.where(hits.hit, hits.distance, 0.0)
    distance = hit_distance + pattern.beam_origin_offset
    lost = rng.random(distance.shape) < pattern.dropout + dropout + 0.3 * (1 - cos_incidence) ** 4
    valid = hits.hit & (distance >= pattern.min_range) & (distance <= pattern.max_range) & ~lost
    noisy = distance + rng.normal(0.0, pattern.range_noise_std, distance.shape)
    along = origins_s.reshape(-1, 3) + (noisy - pattern.beam_origin_offset)[:, None] * directions_s.reshape(-1, 3)
    true = origins_s.reshape(-1, 3) + hit_distance[:, None] * directions_s.reshape(-1, 3)
    intensity = np.clip(reflectivity * (0.35 + 0.65 * cos_incidence) + rng.normal(0, 0.01, distance.shape), 0, 1)
    owner = np.where(valid, scene.owner[tri], NO_RETURN)
    zero = ~valid
    along[zero] = 0.0
    true[~hits.hit] = 0.0
    time = np.arange(pattern.columns) * pattern.scan_period / pattern.columns
    return Scan(points=along.reshape(*shape, 3), range=np.where(valid, noisy, 0.0).reshape(shape),
                reflectivity=np.where(valid, intensity, 0.0).reshape(shape),
                incidence_cos=cos_incidence.reshape(shape), valid=valid.reshape(shape), owner=owner.reshape(shape),
                material=material.reshape(shape),
                true_points=true.reshape(*shape, 3), time=time)
