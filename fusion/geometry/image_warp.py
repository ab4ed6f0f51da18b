"""In-plane warps of a network input image (flip, rotation about its centre) as 3x3 pixel affines.

A warp is the matrix ``M`` with ``(q, 1) = M (p, 1)``: output pixel ``p = (u, v)`` shows input pixel ``q`` (pixel
centres at integer coordinates, u right, v down). The same ``M`` resamples the image (:func:`warp_image`) and
locates every feature pixel's source for its ray (:func:`fusion.geometry.rays.warped_feature_rays`).
"""
from __future__ import annotations

import math

import cv2
import numpy as np


def flip_rotate(input_size: tuple[int, int], flip: bool, angle: float) -> np.ndarray:
    """``[3, 3]`` output -> input affine of a horizontal flip followed by a turn of the content by ``angle`` radians
    about the image centre (clockwise on screen, as v points down) of a ``(w, h)`` image."""
    width, height = input_size
    cx, cy = (width - 1) / 2, (height - 1) / 2
    c, s = math.cos(angle), math.sin(angle)
    unturn = np.array([[c, s, cx - c * cx - s * cy], [-s, c, cy + s * cx - c * cy], [0.0, 0.0, 1.0]])
    mirror = np.array([[-1.0, 0.0, width - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) if flip else np.eye(3)
    return mirror @ unturn


def warp_image(image: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """``image [h, w, C]`` resampled bilinearly by the output -> input affine ``warp [3, 3]``; black outside."""
    height, width = image.shape[:2]
    out = cv2.warpAffine(image, warp[:2], (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape(image.shape)
