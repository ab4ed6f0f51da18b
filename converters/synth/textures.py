"""Procedural surface appearance anchored to surface coordinates (so it moves with the surface between frames).

``surface_appearance`` returns per hit the linear RGB colour, the LiDAR reflectivity and the dropout probability
after the texture (lane markings, paving joints, facade windows, grass patches) is applied.
"""
from __future__ import annotations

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


def value_noise(x, y, scale=1.0):
    """Smooth noise in [0, 1) at surface coordinates ``x, y (...)`` (metres); ``scale`` stretches the pattern."""
    size = NOISE_TILE.shape[0]
    step = NOISE_TEXEL * scale
    col = (np.asarray(x) / step).astype(np.int64) % size
    row = (np.asarray(y) / step).astype(np.int64) % size
    return NOISE_TILE[row, col]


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


def surface_appearance(material, base_colour, uv_at, normal_z):
    """Colour ``(N, 3)``, reflectivity ``(N,)``, dropout ``(N,)`` for hits with ``material (N,)``, triangle
    colour ``base_colour (N, 3)`` and normal z ``(N,)``; ``uv_at(rows)`` returns the texture coordinates
    ``(n, 2)`` of the given hit rows (only textured materials are asked for)."""
    colour = base_colour.astype(np.float32, copy=True)
    reflectivity = REFLECTIVITY[material]
    dropout = DROPOUT[material]
    rows = np.flatnonzero(TEXTURED[material])
    if rows.size == 0:
        return colour, reflectivity, dropout
    uv = uv_at(rows)
    u, v = uv[:, 0], uv[:, 1]
    sub_material = material[rows]
    sub_colour = colour[rows]
    sub_reflectivity = reflectivity[rows]
    sub_dropout = dropout[rows]

    road = sub_material == MATERIAL_INDEX["road"]
    if road.any():
        grain = 0.8 + 0.4 * value_noise(u[road], v[road], 1.0)
        paint = _road_paint(u[road], v[road])
        idx = np.flatnonzero(road)
        sub_colour[idx] *= grain[:, None]
        sub_colour[idx[paint]] = _PAINT_COLOUR
        sub_reflectivity[idx[paint]] = _PAINT_REFLECTIVITY

    for name, scale, depth in (("terrain", 2.0, 0.6), ("sidewalk", 0.5, 0.2)):
        mask = sub_material == MATERIAL_INDEX[name]
        if mask.any():
            shade = 1 - depth / 2 + depth * value_noise(u[mask], v[mask], scale)
            if name == "sidewalk":
                joints = (np.mod(u[mask], 0.6) < 0.03) | (np.mod(v[mask], 0.6) < 0.03)
                shade = np.where(joints, np.float32(0.7) * shade, shade)
            sub_colour[mask] *= shade[:, None]
            sub_reflectivity[mask] *= shade

    facade = (sub_material == MATERIAL_INDEX["facade"]) & (np.abs(normal_z[rows]) < 0.5)
    if facade.any():
        idx = np.flatnonzero(facade)[facade_windows(u[facade], v[facade])]
        sub_colour[idx] = _GLASS.colour
        sub_reflectivity[idx] = _GLASS.reflectivity
        sub_dropout[idx] = _GLASS.dropout
    colour[rows] = sub_colour
    reflectivity[rows] = sub_reflectivity
    dropout[rows] = sub_dropout
    return colour, reflectivity, dropout
