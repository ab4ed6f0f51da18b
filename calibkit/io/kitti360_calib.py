"""KITTI-360 rigid-transform files (``calib_cam_to_pose.txt``, ``calib_cam_to_velo.txt``): 12 numbers per entry,
a row-major 3x4 ``[R | t]`` completed to 4x4."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from calibkit.errors import CalibrationError


def parse_transforms(text: str, path: str = "<text>") -> dict[str, np.ndarray]:
    """``{name: 4x4}`` for ``name: 12 numbers`` lines; a file with one bare line of 12 numbers gives ``{"": T}``."""
    transforms = {}
    for number, line in enumerate(text.replace("\r\n", "\n").split("\n"), start=1):
        if not line.strip():
            continue
        name, _, values = line.rpartition(":") if ":" in line else ("", "", line)
        try:
            numbers = np.array([float(token) for token in values.split()])
        except ValueError:
            raise CalibrationError(f"{path}:{number}: {name.strip() or 'transform'}: not a number") from None
        if numbers.size != 12 or not np.all(np.isfinite(numbers)):
            raise CalibrationError(f"{path}:{number}: {name.strip() or 'transform'}: expected 12 finite numbers, "
                                   f"got {numbers.size}")
        matrix = np.eye(4)
        matrix[:3] = numbers.reshape(3, 4)
        transforms[name.strip()] = matrix
    if not transforms:
        raise CalibrationError(f"{path}: no transforms in the file")
    return transforms


def read_transforms(path) -> dict[str, np.ndarray]:
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise CalibrationError(f"{path}: cannot read ({error.strerror})") from None
    return parse_transforms(text, str(path))
