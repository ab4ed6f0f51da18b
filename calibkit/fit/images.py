"""Calibration image sets: the files named on the command line and their 8-bit grey pixels."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calibkit.cli_support import UserError

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def collect_images(paths) -> list[Path]:
    """Image files named by ``paths`` (files or folders, folders non-recursive), sorted per folder."""
    files = []
    for text in paths:
        path = Path(text)
        if path.is_dir():
            files += sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        elif path.is_file():
            files.append(path)
        else:
            raise UserError(f"{path}: no such file or folder")
    if not files:
        raise UserError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) found in {' '.join(map(str, paths))}")
    return files


def read_grey(path: Path, size=None) -> np.ndarray:
    """8-bit grey image (H, W); ``size`` = expected (W, H)."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise UserError(f"{path}: not a readable image")
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        raise UserError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, the others are {size[0]}x{size[1]}")
    return image
