"""Per-pixel ray lookup tables, computed once per camera and image geometry and cached in memory and on disk.

A table maps every pixel of a (possibly resized, cropped and again resized) image to the unit ray of the
camera's true model, in the camera frame (x right, y down, z forward).  Pixel-centre rule: a crop by
``(dx, dy)`` maps coordinates as ``c' = c - (dx, dy)``; a resize by factor ``s`` as ``c' = (c + 0.5) s - 0.5``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from collections import OrderedDict
from pathlib import Path

import numpy as np

from calibkit.cli_support import UserError
from calibkit.models.base import CameraModel

FORMAT_VERSION = 1
ROWS_PER_BLOCK_PIXELS = 1 << 16  # block size that keeps the per-pixel arithmetic inside the CPU cache
_MEMORY: OrderedDict[str, "RayTable"] = OrderedDict()
_MEMORY_ENTRIES = 16


@dataclasses.dataclass(frozen=True)
class RayTable:
    """``rays`` (h, w, 3) unit rays in the camera frame and ``valid`` (h, w) bool, for the output image."""

    rays: np.ndarray
    valid: np.ndarray
    key: str

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the image the table describes."""
        return self.valid.shape[1], self.valid.shape[0]


def default_cache_dir() -> Path:
    """``$CALIBKIT_CACHE`` or ``~/.cache/calibkit``; ray tables live in its ``ray_tables`` folder."""
    return Path(os.environ.get("CALIBKIT_CACHE", Path.home() / ".cache" / "calibkit")) / "ray_tables"


def source_pixel_grid(camera_size, image_size=None, crop=None, resize=None):
    """Calibrated-image coordinates ``(u, v)``, each (h, w) float64, of every output pixel.

    ``image_size`` (W, H) is the size of the image at hand (a uniform or anisotropic resize of the calibrated
    image when it differs from ``camera_size``); ``crop = (x0, y0, w, h)`` is taken from that image and
    ``resize = (w', h')`` is applied last.
    """
    cal_w, cal_h = camera_size
    image_w, image_h = image_size or camera_size
    x0, y0, crop_w, crop_h = crop or (0, 0, image_w, image_h)
    if not (0 <= x0 and 0 <= y0 and crop_w > 0 and crop_h > 0 and x0 + crop_w <= image_w and y0 + crop_h <= image_h):
        raise UserError(f"crop: {tuple(crop)} does not fit inside the {image_w}x{image_h} image")
    out_w, out_h = resize or (crop_w, crop_h)
    if out_w <= 0 or out_h <= 0:
        raise UserError(f"resize: sizes must be positive, got {tuple(resize)}")

    def axis(n_out, n_crop, offset, n_image, n_cal):
        c = np.arange(n_out, dtype=np.float64)
        c = (c + 0.5) * (n_crop / n_out) - 0.5 + offset  # undo the final resize, then the crop
        return (c + 0.5) * (n_cal / n_image) - 0.5  # undo the resize of the calibrated image

    u = axis(out_w, crop_w, x0, image_w, cal_w)
    v = axis(out_h, crop_h, y0, image_h, cal_h)
    return np.broadcast_to(u[None, :], (out_h, out_w)), np.broadcast_to(v[:, None], (out_h, out_w))


def table_key(camera: CameraModel, image_size, crop, resize, dtype) -> str:
    """Hash of everything the table depends on."""
    description = {"version": FORMAT_VERSION, "camera": camera.fingerprint(),
                   "image_size": list(image_size or camera.size), "crop": list(crop) if crop else None,
                   "resize": list(resize) if resize else None, "dtype": np.dtype(dtype).name}
    return hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()


def compute_ray_table(camera: CameraModel, image_size=None, crop=None, resize=None, dtype=np.float32):
    """Build the table without any cache: ``(rays, valid)``."""
    u, v = source_pixel_grid(camera.size, image_size, crop, resize)
    height, width = u.shape
    rays = np.empty((height, width, 3), dtype=dtype)
    valid = np.empty((height, width), dtype=bool)
    rows = max(1, ROWS_PER_BLOCK_PIXELS // width)
    for start in range(0, height, rows):
        block = np.stack([u[start:start + rows], v[start:start + rows]], axis=-1)
        block_rays, block_valid = camera.unproject(block)
        rays[start:start + rows] = block_rays
        valid[start:start + rows] = block_valid
    return rays, valid


def ray_table(camera: CameraModel, image_size=None, crop=None, resize=None, dtype=np.float32,
              cache_dir: str | os.PathLike | None | bool = None) -> RayTable:
    """The cached ray table of ``camera`` for the given image geometry (see ``source_pixel_grid``).

    Tables are kept in memory and in ``cache_dir`` (default ``default_cache_dir()``; ``False`` disables the
    disk cache).  Returned arrays are read-only and shared between callers.
    """
    key = table_key(camera, image_size, crop, resize, dtype)
    if key in _MEMORY:
        _MEMORY.move_to_end(key)
        return _MEMORY[key]
    directory = None if cache_dir is False else Path(cache_dir) if cache_dir else default_cache_dir()
    table = _read_cached(directory / f"{key}.npz", key) if directory else None
    if table is None:
        rays, valid = compute_ray_table(camera, image_size, crop, resize, dtype)
        table = RayTable(rays, valid, key)
        if directory:
            _write_cached(directory / f"{key}.npz", table)
    table.rays.setflags(write=False)
    table.valid.setflags(write=False)
    _MEMORY[key] = table
    while len(_MEMORY) > _MEMORY_ENTRIES:
        _MEMORY.popitem(last=False)
    return table


def _read_cached(path: Path, key: str) -> RayTable | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None
            return RayTable(data["rays"], data["valid"], key)
    except (OSError, KeyError, ValueError):
        return None


def _write_cached(path: Path, table: RayTable) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".npz", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, rays=table.rays, valid=table.valid, key=np.array(table.key))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
