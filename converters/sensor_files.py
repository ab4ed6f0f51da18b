"""Writing sensor files into a store: 5-float LIDAR_TOP ``.pcd.bin`` (C2) and linked or copied images, atomically
(cropped images: :mod:`converters.image_crop`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from calibkit.cli_support import atomic_write_bytes


def write_lidar(points: np.ndarray, path: Path) -> None:
    """``points`` (N, 4) x, y, z, intensity or (N, 5) with ring, LiDAR frame -> little-endian float32 (N, 5)."""
    cloud = np.zeros((len(points), 5), dtype="<f4")
    cloud[:, :points.shape[1]] = points
    atomic_write_bytes(path, cloud.tobytes())


def place_image(source: Path, target: Path, mode: str) -> None:
    """Link (absolute symbolic link to the resolved source) or copy an image into the store, atomically."""
    if mode == "link":
        target.parent.mkdir(parents=True, exist_ok=True)
        temporary = target.with_name(f".{target.name}.link.tmp")
        temporary.unlink(missing_ok=True)
        temporary.symlink_to(source.resolve())
        temporary.replace(target)
    elif mode == "copy":
        atomic_write_bytes(target, source.read_bytes())
    else:
        raise ValueError(f"unknown image mode {mode!r}")
