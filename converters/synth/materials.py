"""Surface materials: camera colour, LiDAR reflectivity and dropout probability.

``instance_coloured`` materials take the colour of the object instance (paint, clothing, facade) instead of
their base colour.  Reflectivity is the diffuse LiDAR reflectance in [0, 1] (KITTI-360 ``reflectance`` scale).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Material:
    name: str
    colour: tuple[float, float, float]      # linear RGB in [0, 1]
    reflectivity: float
    dropout: float = 0.0                    # extra probability that a LiDAR return is lost
    instance_coloured: bool = False
    emissive: float = 0.0                   # share of the colour shown without shading (lights)


MATERIALS: tuple[Material, ...] = (
    Material("terrain", (0.33, 0.40, 0.20), 0.22),
    Material("road", (0.23, 0.23, 0.24), 0.10),
    Material("sidewalk", (0.55, 0.53, 0.50), 0.28),
    Material("kerb", (0.66, 0.65, 0.62), 0.33),
    Material("facade", (0.70, 0.62, 0.52), 0.30, instance_coloured=True),
    Material("roof", (0.30, 0.22, 0.20), 0.15),
    Material("wall", (0.60, 0.58, 0.55), 0.30),
    Material("body", (0.50, 0.50, 0.50), 0.45, instance_coloured=True),
    Material("glass", (0.10, 0.13, 0.17), 0.05, dropout=0.35),
    Material("tyre", (0.04, 0.04, 0.04), 0.04, dropout=0.10),
    Material("headlight", (0.95, 0.93, 0.80), 0.85, emissive=0.6),
    Material("taillight", (0.80, 0.05, 0.05), 0.85, emissive=0.5),
    Material("cargo", (0.85, 0.85, 0.83), 0.50),
    Material("caravan", (0.92, 0.92, 0.88), 0.55),
    Material("clothing", (0.30, 0.30, 0.50), 0.30, instance_coloured=True),
    Material("trousers", (0.12, 0.14, 0.22), 0.20),
    Material("skin", (0.80, 0.62, 0.50), 0.35),
    Material("metal", (0.45, 0.46, 0.48), 0.40),
    Material("sign", (0.85, 0.10, 0.10), 0.95, instance_coloured=True),
    Material("lamp_glass", (1.00, 0.95, 0.75), 0.60, emissive=0.7),
    Material("signal", (0.10, 0.85, 0.20), 0.60, emissive=0.7),
    Material("plastic", (0.20, 0.45, 0.25), 0.35, instance_coloured=True),
    Material("cardboard", (0.62, 0.46, 0.28), 0.40),
    Material("ego", (0.75, 0.75, 0.77), 0.50),
)
MATERIAL_INDEX = {material.name: index for index, material in enumerate(MATERIALS)}
BASE_COLOURS = np.array([m.colour for m in MATERIALS], dtype=np.float32)
REFLECTIVITY = np.array([m.reflectivity for m in MATERIALS], dtype=np.float32)
DROPOUT = np.array([m.dropout for m in MATERIALS], dtype=np.float32)
INSTANCE_COLOURED = np.array([m.instance_coloured for m in MATERIALS])
EMISSIVE = np.array([m.emissive for m in MATERIALS], dtype=np.float32)

# Instance colour palettes (linear RGB) sampled per object.
PALETTES = {
    "vehicle": [(0.85, 0.85, 0.85), (0.08, 0.08, 0.09), (0.55, 0.56, 0.58), (0.60, 0.06, 0.05), (0.06, 0.15, 0.45),
                (0.30, 0.32, 0.34), (0.85, 0.75, 0.20), (0.10, 0.35, 0.15), (0.95, 0.95, 0.95), (0.35, 0.20, 0.10)],
    "truck": [(0.85, 0.85, 0.85), (0.70, 0.10, 0.08), (0.10, 0.25, 0.60), (0.90, 0.60, 0.10), (0.20, 0.45, 0.20)],
    "bus": [(0.90, 0.85, 0.20), (0.80, 0.12, 0.10), (0.95, 0.95, 0.95), (0.15, 0.40, 0.70)],
    "caravan": [(0.92, 0.92, 0.88), (0.85, 0.82, 0.70)],
    "clothing": [(0.70, 0.10, 0.10), (0.10, 0.20, 0.60), (0.15, 0.15, 0.15), (0.85, 0.85, 0.80), (0.20, 0.50, 0.20),
                 (0.85, 0.55, 0.10), (0.45, 0.30, 0.55)],
    "metal": [(0.45, 0.46, 0.48), (0.25, 0.27, 0.25)],
    "sign": [(0.85, 0.10, 0.10), (0.10, 0.25, 0.75), (0.95, 0.95, 0.95), (0.95, 0.80, 0.10)],
    "plastic": [(0.20, 0.45, 0.25), (0.30, 0.30, 0.32), (0.15, 0.30, 0.60), (0.75, 0.40, 0.10)],
    "cardboard": [(0.62, 0.46, 0.28)],
    "facade": [(0.75, 0.68, 0.55), (0.80, 0.78, 0.74), (0.65, 0.40, 0.30), (0.55, 0.58, 0.62), (0.85, 0.80, 0.62),
               (0.60, 0.52, 0.45)],
}
