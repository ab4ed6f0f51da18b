"""``--images crop WxH``: pre-cropped camera images and the crop's record in ``calibrated_sensor``.

Window: exactly the requested W x H pixels of the source image (never resampled), a horizontal band around the
horizon, the part of a fisheye image the detector uses (the ego body lies below it, the sky above). Its centre is
the source image's centre column and, on that column, the row whose ray is level in the ego frame (zero elevation
through the camera's calibrated rotation); where no pixel of that column sees the horizon, the image's centre row.
The window is then shifted, not shrunk, to lie inside the image. For a level camera the horizon passes through the
principal point, so the window is centred where the fusion reader's ``band_crop`` centres its band by default
(``band_centre = 0.5`` of the height); the paper's crops are ``704x256`` (KITTI-360), ``640x320`` (Dur360BEV) and
``800x384`` (Fisheye3DOD).
Record (agreed with the fusion reader): ``camera_model["image_crop"] = {"source_size": [W_src, H_src],
"window": [x0, y0, w, h]}``, the camera model's parameters stay those of the full source image,
``camera_intrinsic`` is the 3x3 approximation shifted by (-x0, -y0) and sample_data width/height are w, h.
"""
from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from calibkit.cli_support import UserError
from converters.work import BadInput

SIZE = re.compile(r"^(\d+)x(\d+)$")


def parse_size(text: str) -> tuple[int, int]:
    """``"704x256"`` -> (704, 256) (width x height, both positive)."""
    match = SIZE.match(text.strip())
    if not match or not int(match[1]) or not int(match[2]):
        raise UserError(f"--images crop: expected WxH with positive integers (e.g. 704x256), got {text!r}")
    return int(match[1]), int(match[2])


def horizon_row(camera, ego_from_camera: np.ndarray) -> float:
    """Row of the source image's centre column whose ray is level in the ego frame (z up); NaN when none."""
    column = camera.width // 2
    rows = np.arange(camera.height, dtype=np.float64)
    rays, valid = camera.unproject(np.stack([np.full_like(rows, column), rows], axis=1))
    elevation = np.where(valid, (rays @ np.asarray(ego_from_camera)[:3, :3].T)[:, 2], np.nan)
    sign = np.sign(elevation)
    crossings = np.flatnonzero(sign[:-1] * sign[1:] <= 0)
    if not len(crossings):
        return float("nan")
    top = crossings[np.argmin(np.abs(crossings - camera.height / 2))]
    upper, lower = elevation[top], elevation[top + 1]
    return float(top + (upper / (upper - lower) if upper != lower else 0.0))


def crop_window(camera, ego_from_camera: np.ndarray, size: tuple[int, int], name: str) -> tuple[int, int, int, int]:
    """``(x0, y0, w, h)`` of the ``size`` = (w, h) band around the horizon of ``camera``'s full image."""
    width, height = size
    if width > camera.width or height > camera.height:
        raise BadInput(f"{name}: --images crop {width}x{height} does not fit the {camera.width}x{camera.height} "
                       "source image")
    row = horizon_row(camera, ego_from_camera)
    centre_y = camera.height / 2 if np.isnan(row) else row + 0.5
    x0 = (camera.width - width) // 2
    y0 = int(np.clip(np.floor(centre_y - height / 2 + 0.5), 0, camera.height - height))
    return x0, y0, width, height


def cropped_record(camera_model: dict, intrinsic: list, window: tuple[int, int, int, int]) -> tuple[dict, list]:
    """``camera_model`` with its ``image_crop`` entry and ``camera_intrinsic`` shifted to the window."""
    x0, y0 = window[:2]
    model = {**camera_model, "image_crop": {"source_size": [camera_model["width"], camera_model["height"]],
                                            "window": [int(v) for v in window]}}
    shifted = [list(map(float, row)) for row in intrinsic]
    shifted[0][2] -= x0
    shifted[1][2] -= y0
    return model, shifted


def read_window(path: Path, source_size: tuple[int, int], window: tuple[int, int, int, int]) -> np.ndarray:
    """The ``window`` of the image file ``path`` (channels and bit depth unchanged); BadInput naming the file when
    it is missing, undecodable or not ``source_size`` = (W, H)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise BadInput(f"{path}: missing or unreadable image")
    return cut_window(image, source_size, window, str(path))


def cut_window(image: np.ndarray, source_size: tuple[int, int], window: tuple[int, int, int, int],
               name: str) -> np.ndarray:
    """The ``window`` of a decoded full-size ``image``; BadInput naming ``name`` when it is not ``source_size``."""
    if (image.shape[1], image.shape[0]) != tuple(source_size):
        raise BadInput(f"{name}: image is {image.shape[1]}x{image.shape[0]}, the camera model is for "
                       f"{source_size[0]}x{source_size[1]}")
    x0, y0, width, height = window
    return np.ascontiguousarray(image[y0:y0 + height, x0:x0 + width])

