"""The package's default camera rig: KITTI-360's two lateral MEI fisheyes with their real calibration.

Frames: camera = OpenCV (x right, y down, z forward); KITTI-360 pose = GPS/IMU frame (x forward, y right, z down),
the frame of ``calib_cam_to_pose.txt``; ego = the project's FLU frame (x forward, y left, z up) at the IMU origin,
``T_ego<-pose = diag(1, -1, -1)``.
"""
from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import numpy as np

from calibkit.io import load_camera
from calibkit.io.kitti360_calib import read_transforms
from calibkit.models import CameraModel

EGO_FROM_POSE = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclasses.dataclass(frozen=True)
class RigCamera:
    """One camera of a rig: ``pose_from_camera`` and ``ego_from_camera`` are 4x4 camera->frame transforms."""

    name: str
    camera: CameraModel
    pose_from_camera: np.ndarray
    looks: str

    @property
    def ego_from_camera(self) -> np.ndarray:
        return EGO_FROM_POSE @ self.pose_from_camera


def kitti360_calibration_dir() -> Path:
    """Folder of the packaged KITTI-360 calibration files (the layout of the dataset's ``calibration/``)."""
    return Path(str(resources.files("calibkit") / "data"))


def default_rig() -> dict[str, RigCamera]:
    """KITTI-360 ``image_02`` (looks left) and ``image_03`` (looks right), radial-only MEI as the official
    devkit projects them, keyed by camera name."""
    folder = kitti360_calibration_dir()
    to_pose = read_transforms(folder / "calib_cam_to_pose.txt")
    return {name: RigCamera(name, load_camera(folder / f"{name}.yaml", tangential=False), to_pose[name], looks)
            for name, looks in (("image_02", "left"), ("image_03", "right"))}
