"""The camera of a store's ``calibrated_sensor.camera_model`` record (docs/store-format.md §3.3, §3.7).

A record is either the project's form (``model``, ``width``, ``height``, ``parameters``) or the flat form with a
``type`` key. ``image_crop`` marks a pre-cropped image: the model describes the source image and a pixel of the
stored image is the source pixel minus the window's ``(x0, y0)``.
"""
from __future__ import annotations

from calibkit.io import camera_from_dict
from calibkit.models import CameraModel


def store_camera(camera_model: dict, where: str = "<dict>") -> tuple[CameraModel, tuple[int, int]]:
    """``(camera of the source image, (x0, y0) of the stored image in it)``; CalibrationError names ``where``."""
    document = {k: v for k, v in camera_model.items() if k != "image_crop"}
    if "model" not in document and "type" in document:
        document = {"model": document["type"], "width": document.get("width"), "height": document.get("height"),
                    "parameters": {k: v for k, v in document.items() if k not in ("type", "width", "height")}}
    window = (camera_model.get("image_crop") or {}).get("window") or (0, 0)
    return camera_from_dict(document, where), (int(window[0]), int(window[1]))
