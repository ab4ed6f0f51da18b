"""Camera images by ray casting the per-pixel rays of a calibkit ray table.

Shading: Lambertian sun + sky ambient light on the procedural surface colours, emissive lights, a sky gradient
for rays that hit nothing, distance haze, sensor noise; linear RGB is encoded to sRGB 8-bit.  The instance mask
holds the owner of the surface seen by each pixel: actor index (>= 0), ``SCENERY``, ``EGO``, ``SKY`` or
``OUTSIDE`` (pixels outside the lens' valid area, black in the image).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converters.synth.materials import EMISSIVE
from converters.synth.raycast import Caster
from converters.synth.textures import surface_appearance

SKY = -3
OUTSIDE = -4
_SKY_HORIZON = np.array([0.75, 0.82, 0.90], np.float32)
_SKY_ZENITH = np.array([0.25, 0.45, 0.80], np.float32)
HAZE_DISTANCE = 400.0
AMBIENT = 0.38
NOISE_STD = 1.5          # 8-bit sensor noise
_LUT_SIZE = 4096


def _srgb_lut():
    linear = np.linspace(0.0, 1.0, _LUT_SIZE)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)
    return (encoded * 255).astype(np.float32)


_SRGB = _srgb_lut()


@dataclass(frozen=True)
class Rendering:
    image: np.ndarray      # (h, w, 3) uint8 RGB
    instance: np.ndarray   # (h, w) int32 owner per pixel
    depth: np.ndarray      # (h, w) float32 distance along the ray (inf: sky/outside)


def srgb_encode(linear):
    """Linear RGB in [0, 1] ``(...)`` -> sRGB on the 0..255 scale (float32, via a 4096-entry table)."""
    index = (np.clip(linear, 0.0, 1.0) * (_LUT_SIZE - 1) + 0.5).astype(np.int32)
    return _SRGB[index]


def within_field_of_view(rays: np.ndarray, valid: np.ndarray, fov_deg: float) -> np.ndarray:
    """``valid (h, w)`` restricted to rays ``(h, w, 3)`` at most ``fov_deg / 2`` off the optical axis (the lens'
    image circle; pixels outside it stay black)."""
    with np.errstate(invalid="ignore"):
        return valid & (rays[..., 2] >= np.cos(np.radians(fov_deg / 2)))


def render(caster: Caster, pose_scene_camera: np.ndarray, rays: np.ndarray, valid: np.ndarray,
           sun_direction: np.ndarray, rng: np.random.Generator) -> Rendering:
    """Render rays ``(h, w, 3)`` (camera frame, OpenCV axes) with ``valid (h, w)`` from ``pose_scene_camera``."""
    height, width = valid.shape
    index = np.flatnonzero(valid.reshape(-1))
    rotation = pose_scene_camera[:3, :3].astype(np.float32)
    directions = rays.reshape(-1, 3)[index] @ rotation.T
    hits = caster.cast(pose_scene_camera[:3, 3], directions)
    scene = caster.scene
    tri = np.maximum(hits.triangle, 0)
    material = scene.material[tri]
    colour, _, _ = surface_appearance(material, scene.colour[tri], lambda rows: caster.interpolate_uv(hits, rows),
                                      hits.normal[:, 2])
    normal = hits.normal
    diffuse = np.maximum(normal @ np.asarray(sun_direction, np.float32), 0)
    emissive = EMISSIVE[material]
    light = (1 - emissive) * (AMBIENT * (0.75 + 0.25 * normal[:, 2]) + 0.75 * diffuse) + emissive
    haze = np.exp(hits.distance * np.float32(-1.0 / HAZE_DISTANCE))          # 0 where nothing was hit
    sky = _SKY_HORIZON + (_SKY_ZENITH - _SKY_HORIZON) * np.sqrt(np.clip(directions[:, 2:3], 0.0, 1.0))
    pixel = colour * (light * haze)[:, None] + sky * (1 - haze)[:, None]

    value = srgb_encode(pixel)
    value += rng.standard_normal(value.shape, dtype=np.float32) * np.float32(NOISE_STD)
    image = np.zeros((height * width, 3), np.uint8)
    image[index] = np.clip(value + 0.5, 0, 255).astype(np.uint8)
    instance = np.full(height * width, OUTSIDE, np.int32)
    instance[index] = np.where(hits.hit, scene.owner[tri], SKY)
    depth = np.full(height * width, np.inf, np.float32)
    depth[index] = hits.distance
    return Rendering(image.reshape(height, width, 3), instance.reshape(height, width), depth.reshape(height, width))
