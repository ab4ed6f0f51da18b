"""The rays a body-mounted camera casts each frame, and the pixels that always see the ego body.

Camera and ego body are rigid in the vehicle frame, so which pixels see the body, and their hits, are found once
per camera by casting against the body alone (nothing fits between a body-mounted camera and the body); each
frame then casts only the other valid pixels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converters.synth.raycast import Caster
from converters.synth.scene import ego_body, scene_mesh


@dataclass(frozen=True)
class CameraView:
    shape: tuple[int, int]      # (h, w) of the image
    cast_pixels: np.ndarray     # (n,) flat indices of the valid pixels cast each frame
    cast_rays: np.ndarray       # (n, 3) float32 unit rays of those pixels (camera frame)
    ego_pixels: np.ndarray      # (m,) flat indices of the pixels that see the ego body
    ego_rays: np.ndarray        # (m, 3) float32 their rays (camera frame)
    ego_distance: np.ndarray    # (m,) float32 distance to the body along the ray
    ego_normal: np.ndarray      # (m, 3) float32 body normal facing the camera (camera frame)
    ego_material: np.ndarray    # (m,) material index
    ego_colour: np.ndarray      # (m, 3) float32 linear RGB

    @property
    def pixels(self) -> np.ndarray:
        """Flat pixel indices in shading order: the cast pixels, then the ego-body pixels."""
        return np.concatenate([self.cast_pixels, self.ego_pixels])


def camera_view(rays: np.ndarray, valid: np.ndarray, vehicle_from_camera: np.ndarray | None = None) -> CameraView:
    """Split the valid pixels of a ray table ``rays (h, w, 3)``, ``valid (h, w)``; with ``vehicle_from_camera``
    (4x4, the camera mounted on the ego vehicle) the pixels that see the ego body are set apart."""
    pixels = np.flatnonzero(valid.reshape(-1))
    directions = np.ascontiguousarray(rays.reshape(-1, 3)[pixels], dtype=np.float32)
    ego = np.zeros(len(pixels), bool)
    if vehicle_from_camera is not None:
        body = Caster(scene_mesh(ego_body(np.eye(4)), np.zeros(3)))
        hits = body.cast(np.asarray(vehicle_from_camera[:3, 3], np.float32),
                         directions @ np.asarray(vehicle_from_camera[:3, :3], np.float32).T)
        ego = hits.hit
        triangle = hits.triangle[ego]
        ego_distance, ego_normal = hits.distance[ego], hits.normal[ego] @ vehicle_from_camera[:3, :3]
        ego_material, ego_colour = body.scene.material[triangle], body.scene.colour[triangle]
    else:
        ego_distance, ego_normal = np.zeros(0, np.float32), np.zeros((0, 3), np.float32)
        ego_material, ego_colour = np.zeros(0, np.int16), np.zeros((0, 3), np.float32)
    return CameraView(shape=valid.shape, cast_pixels=pixels[~ego], cast_rays=directions[~ego],
                      ego_pixels=pixels[ego], ego_rays=directions[ego], ego_distance=ego_distance,
                      ego_normal=ego_normal.astype(np.float32), ego_material=ego_material, ego_colour=ego_colour)
