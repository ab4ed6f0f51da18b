"""Dur360BEV dual-fisheye frames: split into upright lens images, map pixels back, and the rigid lens transform.

A stored frame (H, 2H) holds the rear lens in the left half rotated 90° counter-clockwise and the front lens in
the right half rotated 90° clockwise; the front lens is the right half of the loader's pre-processed image, as
``convertkit dur360bev`` names it CAM_FRONT (:mod:`calibkit.dur360bev_rig`).  Upright pixels are those
of each lens's own camera (OpenCV frame); ``front_from_rear`` (4, 4) maps rear-camera points into the front camera.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.dur360bev_rig import upright_halves
from calibkit.errors import CalibrationError
from calibkit.fit.pose import pose_from_rays, refine_pose

LENSES = ("front", "rear")
BACK_TO_BACK = np.diag([-1.0, 1.0, -1.0, 1.0])  # nominal front_from_rear of two lenses looking apart
RIG_AGREEMENT_DEG = 2.0  # a shared view's lens-to-lens transform this close to the medoid's agrees with it
RIG_AGREEMENT_M = 0.02
RIG_MIN_AGREEING = 2  # and at least this many (and half of the shared views) must agree


def split_dual(image: np.ndarray) -> dict[str, np.ndarray]:
    """Upright lens images {"front", "rear"} (H, H) of a stored (H, 2H) frame."""
    height, width = image.shape[:2]
    if width != 2 * height:
        raise CalibrationError(f"dual-fisheye frames must be twice as wide as high, got {width}x{height}")
    halves = upright_halves(image)
    return {"front": halves["CAM_FRONT"], "rear": halves["CAM_BACK"]}


def stored_from_upright(pixels: np.ndarray, height: int, lens: str) -> np.ndarray:
    """Upright lens pixels (..., 2) -> pixels (..., 2) of the stored frame."""
    u, v = pixels[..., 0], pixels[..., 1]
    if lens == "rear":
        return np.stack([v, height - 1 - u], -1)
    return np.stack([2 * height - 1 - v, u], -1)


def upright_from_stored(pixels: np.ndarray, height: int, lens: str) -> np.ndarray:
    """Stored-frame pixels (..., 2) -> upright pixels (..., 2) of ``lens``."""
    s, t = pixels[..., 0], pixels[..., 1]
    if lens == "rear":
        return np.stack([height - 1 - t, s], -1)
    return np.stack([t, 2 * height - 1 - s], -1)


def _pose(camera, board, pixels):
    rays, valid = camera.unproject(pixels)
    if not np.all(valid):
        return None
    return refine_pose(camera, board, pixels, pose_from_rays(board[:, :2], rays))[0]


def shared_view_transforms(cameras: dict, board: np.ndarray, shared: list[tuple[np.ndarray, np.ndarray]]):
    """Per shared view, ``front_from_rear`` (K, 4, 4) from its two board poses (views whose pose fails are left
    out). ``shared`` lists (front pixels (M, 2), rear pixels (M, 2)) in upright coordinates of the same board; the
    board order must be unambiguous (``cols + rows`` odd)."""
    transforms = []
    for front_pixels, rear_pixels in shared:
        front, rear = _pose(cameras["front"], board, front_pixels), _pose(cameras["rear"], board, rear_pixels)
        if front is not None and rear is not None:
            transforms.append(front @ np.linalg.inv(rear))
    return np.array(transforms).reshape(-1, 4, 4)


def agreeing_views(transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(agree (K,) bool, rotation (K,) deg and translation (K,) m distances to the medoid) of per-view
    transforms (K, 4, 4): a view agrees when it lies within ``RIG_AGREEMENT_DEG`` and ``RIG_AGREEMENT_M`` of the
    medoid (the view with the smallest summed rotation distance to the others)."""
    rotations = Rotation.from_matrix(transforms[:, :3, :3])
    pairwise = np.array([(rotations * rotation.inv()).magnitude() for rotation in rotations])
    medoid = int(np.argmin(pairwise.sum(1)))
    angle = np.degrees(pairwise[medoid])
    offset = np.linalg.norm(transforms[:, :3, 3] - transforms[medoid, :3, 3], axis=1)
    return (angle <= RIG_AGREEMENT_DEG) & (offset <= RIG_AGREEMENT_M), angle, offset


def rig_from_shared_views(cameras: dict, board: np.ndarray, shared: list[tuple[np.ndarray, np.ndarray]]):
    """``(front_from_rear (4, 4), per-view rotation spread deg)`` from boards seen whole by both lenses
    (:func:`shared_view_transforms`): rotations averaged on SO(3), translations arithmetically."""
    transforms = shared_view_transforms(cameras, board, shared)
    if not len(transforms):
        raise CalibrationError("no board was seen whole by both lenses")
    return average_transform(transforms)


def average_transform(transforms: np.ndarray):
    """``(mean (4, 4), rotation spread (K,) deg)`` of transforms (K, 4, 4)."""
    rotations = Rotation.from_matrix(transforms[:, :3, :3])
    mean = rotations.mean()
    result = np.eye(4)
    result[:3, :3] = mean.as_matrix()
    result[:3, 3] = transforms[:, :3, 3].mean(0)
    spread = np.degrees((rotations * mean.inv()).magnitude())
    return result, spread
