"""Common interface of every camera model.

Frame convention (all models): camera frame x right, y down, z forward (OpenCV); pixel ``(u, v)`` = (column, row)
with pixel centres at integer coordinates.  ``project`` maps points of shape ``(..., 3)`` to pixels ``(..., 2)``
and ``unproject`` maps pixels to unit rays ``(..., 3)``; both return a boolean ``valid`` mask of shape ``(...)``
and accept numpy arrays or torch tensors (torch keeps dtype, device and autograd).  Where ``valid`` is False the
returned values are NaN.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from typing import ClassVar

from calibkit.backend import array_ops
from calibkit.errors import CalibrationError

CONVENTIONS = {
    "camera_frame": "x right, y down, z forward",
    "pixel": "u = column, v = row; pixel centres at integer coordinates (0-based)",
}


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Base class: subclasses are frozen dataclasses whose fields are the calibration parameters."""

    model: ClassVar[str]

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            values = value if isinstance(value, tuple) else (value,)
            for item in values:
                if isinstance(item, bool):
                    continue
                if not isinstance(item, (int, float)) or not math.isfinite(item):
                    raise CalibrationError(f"{field.name}: expected a finite number, got {item!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise CalibrationError(f"{name}: expected a positive integer, got {value!r}")
        self.check()

    def check(self) -> None:
        """Raise CalibrationError for parameters outside the model's domain (subclasses extend)."""

    # --- geometry -------------------------------------------------------------------------------------------
    def project(self, points):
        """Points ``(..., 3)`` in the camera frame -> ``(uv (..., 2), valid (...))``."""
        ops = array_ops(points)
        points = ops.asarray(points)
        uv, valid = self._project(points[..., 0], points[..., 1], points[..., 2], ops)
        return _masked(ops, uv, valid), valid

    def unproject(self, uv):
        """Pixels ``(..., 2)`` -> ``(unit rays (..., 3), valid (...))``."""
        ops = array_ops(uv)
        uv = ops.asarray(uv)
        rays, valid = self._unproject(uv[..., 0], uv[..., 1], ops)
        return _masked(ops, rays, valid), valid

    def _project(self, x, y, z, ops):
        raise NotImplementedError

    def _unproject(self, u, v, ops):
        raise NotImplementedError

    # --- parameters and files -------------------------------------------------------------------------------
    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the calibrated image."""
        return int(self.width), int(self.height)

    def parameters(self) -> dict:
        """Model parameters (everything but the image size) as plain Python values."""
        out = {}
        for field in dataclasses.fields(self):
            if field.name in ("width", "height"):
                continue
            value = getattr(self, field.name)
            out[field.name] = list(value) if isinstance(value, tuple) else value
        return out

    def to_dict(self) -> dict:
        """The project's JSON/YAML form: model, image size, parameters and the stated conventions."""
        return {
            "model": self.model,
            "width": int(self.width),
            "height": int(self.height),
            "parameters": self.parameters(),
            "conventions": dict(CONVENTIONS, **self.extra_conventions()),
        }

    def extra_conventions(self) -> dict:
        """Model-specific notes added to ``conventions`` (e.g. OCam's native parameter frame)."""
        return {}

    def fingerprint(self) -> str:
        """SHA-256 of the exact parameters: equal for equal calibrations, used as a cache key."""
        text = json.dumps({"model": self.model, "width": int(self.width), "height": int(self.height),
                           "parameters": self.parameters()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def replace(self, **changes) -> "CameraModel":
        """A copy with some parameters changed."""
        return dataclasses.replace(self, **changes)

    def save(self, path) -> None:
        """Write the calibration; the format follows the suffix (.json, .yaml/.yml, .txt = OCamCalib)."""
        from calibkit.io import save_camera

        save_camera(self, path)


def _masked(ops, values, valid):
    """``values`` with NaN wherever ``valid`` is False (keeps the gradient of valid entries)."""
    nan = ops.full_like(values, float("nan"))
    return ops.where(valid[..., None], values, nan)


def positive(name: str, value: float) -> None:
    if not value > 0:
        raise CalibrationError(f"{name}: must be positive, got {value!r}")


def non_negative(name: str, value: float) -> None:
    if not value >= 0:
        raise CalibrationError(f"{name}: must not be negative, got {value!r}")


def in_range(name: str, value: float, low: float, high: float) -> None:
    if not low <= value <= high:
        raise CalibrationError(f"{name}: must lie in [{low}, {high}], got {value!r}")
