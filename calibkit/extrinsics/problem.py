"""What every extrinsic method receives and returns.

Convention: ``camera_from_lidar`` is the 4x4 ``T_camera<-lidar`` with ``p_camera = T p_lidar``; camera frame
x right, y down, z forward (OpenCV); LiDAR frame as its scans store points.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.extrinsics.frames import Frame

CONVENTION = "p_camera = T_camera<-lidar p_lidar; camera frame x right, y down, z forward"


@dataclass(frozen=True)
class CameraInput:
    name: str                          # label in reports (the camera file's stem unless given)
    file: str
    model: object                      # a calibkit CameraModel
    initial: np.ndarray | None = None  # (4, 4) starting T_camera<-lidar (from --init), when given


@dataclass(frozen=True)
class ExtrinsicRequest:
    cameras: tuple[CameraInput, ...]
    frames: tuple[Frame, ...] = ()     # scans paired with one image per camera (board, targetless)
    pairs_files: tuple[str, ...] = ()  # one PAIRS.json per camera (correspondences)
    pattern: tuple[int, int] | None = None   # board inner corners (cols, rows), OpenCV's convention
    square: float | None = None              # board square size, metres
    objective: str = "edges"                 # targetless: "edges" (distance transform) or "mi"
    notes: tuple[str, ...] = ()              # about the inputs (e.g. frames left unpaired), for the report


@dataclass
class ExtrinsicResult:
    camera_from_lidar: np.ndarray      # (4, 4)
    rotation_std_deg: np.ndarray       # (3,) about the camera axes
    translation_std_m: np.ndarray      # (3,)
    residual_rms: float
    residual_unit: str                 # e.g. "deg", "px", "m"
    per_frame: list[dict] = field(default_factory=list)  # {"frame": name, <figure>: value, ...}
    notes: list[str] = field(default_factory=list)       # what could not be determined, warnings
