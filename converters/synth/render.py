"""Camera images by ray casting the per-pixel rays of a calibkit ray table (split by ``camera_view``).

Shading: Lambertian sun + sky ambient light on the procedural surface colours, emissive lights, a sky gradient
for rays that hit nothing, distance haze, sensor noise; linear RGB is encoded to sRGB 8-bit.  The instance mask
holds the owner of the surface seen by each pixel: actor index (>= 0), ``SCENERY``, ``EGO``, ``SKY`` or
``OUTSIDE`` (pixels outside the lens' valid area, black in the image).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from converters.synth.camera_view import CameraView
from converters.synth.materials import EMISSIVE
from converters.synth.raycast import Caster
from converters.synth.scene import EGO
from converters.synth.textures import OVERRIDE_COLOUR, surface_texture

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


_SRGB_ROUNDING = _srgb_lut() + np.float32(0.5)      # + 0.5: truncation to uint8 rounds
# Sky term of the colour-table code: [clear, clear * sqrt(up), 1] @ basis (the last row rounds the code).
_SKY_BASIS = np.stack([_SKY_HORIZON * (_LUT_SIZE - 1), (_SKY_ZENITH - _SKY_HORIZON) * (_LUT_SIZE - 1),
                       np.full(3, 0.5, np.float32)])


@dataclass(frozen=True)
class Rendering:
    """``image (h, w, 3)`` uint8 RGB; the ``instance`` and ``depth`` maps are built on first use (writers need only
    the image)."""

    image: np.ndarray
    pixels: np.ndarray          # (n,) flat indices of the shaded pixels: the cast ones, then the ego-body ones
    triangle: np.ndarray        # (c,) triangle hit by each cast pixel (-1: sky)
    scene_owner: np.ndarray     # (T,) owner of each scene triangle
    distance: np.ndarray        # (n,) float32 distance along each shaded pixel's ray (inf: sky)

    @functools.cached_property
    def instance(self) -> np.ndarray:
        """``(h, w)`` int32 owner per pixel (actor index, ``SCENERY``, ``EGO``, ``SKY`` or ``OUTSIDE``)."""
        owner = np.full(len(self.pixels), EGO, np.int32)
        owner[: len(self.triangle)] = np.where(self.triangle >= 0, self.scene_owner[np.maximum(self.triangle, 0)], SKY)
        return self._scatter(owner, OUTSIDE)

    @functools.cached_property
    def depth(self) -> np.ndarray:
        """``(h, w)`` float32 distance along the ray (inf: sky/outside)."""
        return self._scatter(self.distance, np.inf)

    def _scatter(self, values, fill):
        out = np.full(self.image.shape[0] * self.image.shape[1], fill, values.dtype)
        out[self.pixels] = values
        return out.reshape(self.image.shape[:2])


def within_field_of_view(rays: np.ndarray, valid: np.ndarray, fov_deg: float) -> np.ndarray:
    """``valid (h, w)`` restricted to rays ``(h, w, 3)`` at most ``fov_deg / 2`` off the optical axis (the lens'
    image circle; pixels outside it stay black)."""
    with np.errstate(invalid="ignore"):
        return valid & (rays[..., 2] >= np.cos(np.radians(fov_deg / 2)))


def _encode_with_noise(code, rng):
    """Colour-table codes ``(n, 3)`` (linear RGB * (LUT size - 1) + 0.5, any range) -> noisy 8-bit sRGB."""
    np.clip(code, 0.5, _LUT_SIZE - 0.5, out=code)
    value = np.take(_SRGB_ROUNDING, code.astype(np.int32))
    # OpenCV's Gaussian generator (4x numpy's speed), seeded from ``rng``: its state is per thread.
    cv2.setRNGSeed(int(rng.integers(2 ** 31)))
    value += cv2.randn(np.empty_like(value), 0.0, NOISE_STD)
    np.clip(value, 0, 255, out=value)
    return value.astype(np.uint8)


def _scatter_rows(target, rows, values):
    """``target[rows] = values`` for uint8 RGB rows ``(n, 3)``, moved as 3-byte records (several times faster)."""
    target.view("V3").reshape(-1)[rows] = np.ascontiguousarray(values).view("V3").reshape(-1)


def render(caster: Caster, pose_scene_camera: np.ndarray, view: CameraView, sun_direction: np.ndarray,
           rng: np.random.Generator) -> Rendering:
    """Render the pixels of ``view`` (camera frame, OpenCV axes) from ``pose_scene_camera``."""
    rotation = pose_scene_camera[:3, :3].astype(np.float32)
    sun = np.asarray(sun_direction, np.float32)
    hits, directions = caster.cast_from(pose_scene_camera, view.cast_rays)
    scene = caster.scene
    hit = hits.hit
    tri = np.maximum(hits.triangle, 0)
    material = scene.material[tri]
    texture = surface_texture(material, hit, lambda rows: caster.interpolate_uv(hits, rows), hits.normal[:, 2])
    # Ego-body pixels: hits fixed in the camera frame, lit in the scene frame.
    ego_normal_z = view.ego_normal @ rotation[2]
    ego_sun = view.ego_normal @ (rotation.T @ sun)
    # Per pixel (cast pixels, then ego pixels): palette row, shading factor, haze and sky direction.
    palette = np.concatenate([scene.colour, OVERRIDE_COLOUR, view.ego_colour])
    overridden = len(scene.colour) - 1 + texture.override.astype(np.int32)
    row = np.concatenate([np.where(texture.override > 0, overridden, tri),
                          len(scene.colour) + len(OVERRIDE_COLOUR) + np.arange(len(view.ego_pixels))])
    normal_z = np.concatenate([hits.normal[:, 2], ego_normal_z])
    diffuse = np.maximum(np.concatenate([hits.normal @ sun, ego_sun]), 0)
    emissive = EMISSIVE[np.concatenate([material, view.ego_material])]
    distance = np.concatenate([hits.distance, view.ego_distance])
    up = np.concatenate([directions[:, 2], view.ego_rays @ rotation[2]])
    light = (1 - emissive) * (AMBIENT * (0.75 + 0.25 * normal_z) + 0.75 * diffuse) + emissive
    haze = np.exp(distance * np.float32(-1.0 / HAZE_DISTANCE))          # 0 where nothing was hit
    light *= haze * np.float32(_LUT_SIZE - 1)
    light[: len(tri)] *= texture.shade
    clear = 1 - haze
    sky_weights = np.stack([clear, clear * np.sqrt(np.clip(up, 0.0, 1.0)), np.ones_like(clear)], 1)
    code = np.take(palette, row, axis=0)
    code *= light[:, None]
    code += cv2.transform(sky_weights.reshape(-1, 1, 3), _SKY_BASIS.T.copy()).reshape(-1, 3)

    height, width = view.shape
    pixels = view.pixels
    image = np.zeros((height * width, 3), np.uint8)
    _scatter_rows(image, pixels, _encode_with_noise(code, rng))
    return Rendering(image.reshape(height, width, 3), pixels, hits.triangle, scene.owner, distance)
