"""Procedural surface appearance anchored to surface coordinates (so it moves with the surface between frames).

``surface_texture`` returns per hit the texture (lane markings, paving joints, facade windows, grass patches) as
factors on the material's colour and LiDAR reflectivity plus the surfaces (paint, window glass) that replace the
material; ``lidar_response`` applies it to the reflectivity and dropout probability.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from converters.synth import road as rd
from converters.synth.materials import DROPOUT, MATERIAL_INDEX, MATERIALS, REFLECTIVITY

_GLASS = MATERIALS[MATERIAL_INDEX["glass"]]
_PAINT_COLOUR = np.array([0.92, 0.92, 0.88], np.float32)
_PAINT_REFLECTIVITY = 0.65


def _noise_tile(size=512, seed=20240601):
    """Tileable smooth noise in [0, 1): sum of blurred white-noise octaves (periodic borders)."""
    rng = np.random.default_rng(seed)
    tile = np.zeros((size, size), np.float32)
    for sigma, weight in ((1.0, 0.2), (3.0, 0.35), (10.0, 0.45)):
        # Periodic Gaussian blur in the Fourier domain keeps the tile seamless.
        frequency = np.fft.fftfreq(size)
        kernel = np.exp(-2 * (np.pi * sigma) ** 2 * (frequency[:, None] ** 2 + frequency[None, :] ** 2))
        octave = np.fft.ifft2(np.fft.fft2(rng.random((size, size))) * kernel).real.astype(np.float32)
        octave = (octave - octave.min()) / (octave.max() - octave.min())
        tile += weight * octave
    tile = (tile - tile.min()) / (tile.max() - tile.min() + 1e-6)
    tile.setflags(write=False)
    return tile


NOISE_TILE = _noise_tile()
NOISE_TEXEL = 0.08           # metres per tile texel at scale 1
_NOISE_FLAT = NOISE_TILE.reshape(-1)


def value_noise(x, y, scale=1.0):
    """Smooth noise in [0, 1) at surface coordinates ``x, y (...)`` (metres); ``scale`` stretches the pattern."""
    size = NOISE_TILE.shape[0]                   # a power of two: "& (size - 1)" is the periodic wrap
    step = np.float32(1.0 / (NOISE_TEXEL * scale))
    col = (np.asarray(x) * step).astype(np.int64) & (size - 1)
    row = (np.asarray(y) * step).astype(np.int64) & (size - 1)
    return np.take(_NOISE_FLAT, row * size + col)


def _road_paint(s, lateral):
    """Lane markings on the road: dashed centre line, solid lane edges, dashed parking-lane edges."""
    a = np.abs(lateral)
    centre = (a < 0.07) & (np.mod(s, 9.0) < 3.0)
    lane_edge = np.abs(a - rd.LANE_WIDTH) < 0.07
    parking = (np.abs(a - rd.LANE_WIDTH - rd.BIKE_LANE_WIDTH) < 0.06) & (np.mod(s, 4.0) < 2.0)
    return centre | lane_edge | parking


def facade_windows(u, v):
    """Window grid on facades: u along the face, v height above the ground (metres)."""
    return (np.mod(u, 3.2) > 0.8) & (np.mod(u, 3.2) < 2.4) & (np.mod(v, 3.0) > 0.9) & (np.mod(v, 3.0) < 2.3) & (v > 0.6)


TEXTURED = np.zeros(len(MATERIALS), bool)
TEXTURED[[MATERIAL_INDEX[name] for name in ("road", "terrain", "sidewalk", "facade")]] = True
PAINT, GLASS = 1, 2          # Texture.override codes (0: none)
OVERRIDE_COLOUR = np.array([_PAINT_COLOUR, _GLASS.colour], np.float32)          # rows for PAINT, GLASS
_OVERRIDE_REFLECTIVITY = np.array([0.0, _PAINT_REFLECTIVITY, _GLASS.reflectivity], np.float32)


@dataclass(frozen=True)
class Texture:
    """Per hit: ``shade (N,)`` factor on the base colour (1 where overridden), ``reflectance (N,)`` factor on the
    LiDAR reflectivity and ``override (N,)`` int8 code of a surface that replaces the material (``PAINT``: colour
    and reflectivity, ``GLASS``: colour, reflectivity and dropout; 0: none)."""

    shade: np.ndarray
    reflectance: np.ndarray
    override: np.ndarray


def surface_texture(material, hit, uv_at, normal_z) -> Texture:
    """Texture of hits with ``material (N,)``, ``hit (N,)`` and normal z ``(N,)``; ``uv_at(rows)`` returns the
    texture coordinates ``(n, 2)`` of the given hit rows (only textured materials that were hit are asked for)."""
    count = len(material)
    shade = np.ones(count, np.float32)
    reflectance = np.ones(count, np.float32)
    override = np.zeros(count, np.int8)
    rows = np.flatnonzero(TEXTURED[material] & hit)
    if rows.size == 0:
        return Texture(shade, reflectance, override)
    sub_material = material[rows]
    for name in ("road", "terrain", "sidewalk", "facade"):
        group = rows[sub_material == MATERIAL_INDEX[name]]
        if group.size == 0:
            continue
        if name == "facade":
            group = group[np.abs(normal_z[group]) < 0.5]
        uv = uv_at(group)
        u, v = uv[:, 0], uv[:, 1]
        if name == "road":
            paint = _road_paint(u, v)
            shade[group] = np.where(paint, np.float32(1.0), 0.8 + 0.4 * value_noise(u, v, 1.0))
            override[group[paint]] = PAINT
        elif name == "facade":
            override[group[facade_windows(u, v)]] = GLASS
        else:
            scale, depth = (2.0, 0.6) if name == "terrain" else (0.5, 0.2)
            value = (1 - depth / 2) + depth * value_noise(u, v, scale)
            if name == "sidewalk":
                joints = (np.mod(u, 0.6) < 0.03) | (np.mod(v, 0.6) < 0.03)
                value[joints] *= np.float32(0.7)
            shade[group] = value
            reflectance[group] = value
    return Texture(shade, reflectance, override)


def lidar_response(material, hit, uv_at, normal_z):
    """LiDAR reflectivity ``(N,)`` and dropout probability ``(N,)`` of textured hits (see ``surface_texture``)."""
    texture = surface_texture(material, hit, uv_at, normal_z)
    reflectivity = np.where(texture.override > 0, _OVERRIDE_REFLECTIVITY[texture.override],
                            REFLECTIVITY[material] * texture.reflectance)
    dropout = np.where(texture.override == GLASS, np.float32(_GLASS.dropout), DROPOUT[material])
    return reflectivity, dropout
