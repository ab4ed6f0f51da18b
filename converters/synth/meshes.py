"""Mesh templates of the object kinds, built from boxes and prisms inside the unit box [-0.5, 0.5]^3.

Local frame: x = length (front at +x), y = width (left at +y), z = height; the template is scaled by the object
size (l, w, h), so the object lies inside its annotated 3D box.  Every triangle carries the
name of its material (converters.synth.materials).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from converters.synth.materials import MATERIAL_INDEX


@dataclass(frozen=True)
class Template:
    """Triangle soup ``vertices (T, 3, 3)`` in unit coordinates and ``material (T,)`` indices."""

    vertices: np.ndarray
    material: np.ndarray


_BOX_FACES = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                       [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])


def box_triangles(lo, hi):
    """Axis-aligned box ``lo (3,)``..``hi (3,)`` -> triangles ``(12, 3, 3)``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return corners[_BOX_FACES]


def prism_triangles(centre_xy, radius_xy, z_range, sides=8):
    """Vertical prism with a regular ``sides``-gon cross-section whose flats lie ``radius_xy`` from the centre
    along x and y -> triangles ``(4 * sides - 4, 3, 3)``."""
    angles = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    corner = 1.0 / np.cos(np.pi / sides)
    ring = np.stack([centre_xy[0] + corner * radius_xy[0] * np.cos(angles),
                     centre_xy[1] + corner * radius_xy[1] * np.sin(angles)], -1)
    z0, z1 = z_range
    bottom = np.concatenate([ring, np.full((sides, 1), z0)], 1)
    top = np.concatenate([ring, np.full((sides, 1), z1)], 1)
    nxt = np.roll(np.arange(sides), -1)
    idx = np.arange(sides)
    sides_a = np.stack([bottom[idx], bottom[nxt], top[idx]], 1)
    sides_b = np.stack([bottom[nxt], top[nxt], top[idx]], 1)
    fan = np.arange(1, sides - 1)
    caps_top = np.stack([top[np.zeros_like(fan)], top[fan], top[fan + 1]], 1)
    caps_bottom = np.stack([bottom[np.zeros_like(fan)], bottom[fan + 1], bottom[fan]], 1)
    return np.concatenate([sides_a, sides_b, caps_top, caps_bottom], 0)


def _wheels(xs, radius_z=0.32, inset=0.14):
    """Wheels at the given x centres on both sides (tyre material)."""
    parts = []
    for x in xs:
        for y_lo, y_hi in ((0.5 - inset, 0.5), (-0.5, -0.5 + inset)):
            parts.append(("tyre", box_triangles((x - 0.08, y_lo, -0.5), (x + 0.08, y_hi, -0.5 + radius_z))))
    return parts


def _lights(z=(-0.12, -0.02)):
    return [("headlight", box_triangles((0.485, 0.26, z[0]), (0.5, 0.44, z[1]))),
            ("headlight", box_triangles((0.485, -0.44, z[0]), (0.5, -0.26, z[1]))),
            ("taillight", box_triangles((-0.5, 0.28, z[0] + 0.05), (-0.485, 0.45, z[1] + 0.05))),
            ("taillight", box_triangles((-0.5, -0.45, z[0] + 0.05), (-0.485, -0.28, z[1] + 0.05)))]


def _rider(x=0.0, z_seat=-0.12):
    return [("trousers", box_triangles((x - 0.12, -0.2, z_seat - 0.3), (x + 0.12, 0.2, z_seat + 0.05))),
            ("metal", box_triangles((0.28, -0.5, 0.2), (0.34, 0.5, 0.26))),
            ("clothing", box_triangles((x - 0.14, -0.32, z_seat + 0.05), (x + 0.12, 0.32, 0.36))),
            ("clothing", box_triangles((x + 0.05, -0.3, 0.22), (x + 0.32, 0.3, 0.3))),
            ("skin", box_triangles((x - 0.07, -0.14, 0.36), (x + 0.07, 0.14, 0.5)))]


def _two_wheeler(frame_material, wheel_top):
    return [("tyre", box_triangles((0.22, -0.07, -0.5), (0.5, 0.07, wheel_top))),
            ("tyre", box_triangles((-0.5, -0.07, -0.5), (-0.22, 0.07, wheel_top))),
            (frame_material, box_triangles((-0.32, -0.1, wheel_top - 0.12), (0.32, 0.1, wheel_top + 0.06)))]


_TEMPLATES = {
    "car": lambda: [("body", box_triangles((-0.49, -0.48, -0.34), (0.49, 0.48, 0.10))),
                    ("glass", box_triangles((-0.30, -0.44, 0.10), (0.24, 0.44, 0.45))),
                    ("body", box_triangles((-0.28, -0.43, 0.45), (0.20, 0.43, 0.5)))] + _wheels((0.30, -0.30)) + _lights(),
    "van": lambda: [("body", box_triangles((-0.49, -0.48, -0.38), (0.45, 0.48, 0.5))),
                    ("glass", box_triangles((0.40, -0.45, 0.02), (0.5, 0.45, 0.40))),
                    ("body", box_triangles((0.40, -0.48, -0.38), (0.49, 0.48, 0.02))),
                    ("glass", box_triangles((-0.40, -0.5, 0.12), (0.36, 0.5, 0.36)))] + _wheels((0.32, -0.32), 0.26)
                   + _lights((-0.25, -0.17)),
    "truck": lambda: [("body", box_triangles((0.30, -0.48, -0.36), (0.49, 0.48, 0.30))),
                      ("glass", box_triangles((0.46, -0.44, 0.02), (0.5, 0.44, 0.26))),
                      ("cargo", box_triangles((-0.5, -0.5, -0.30), (0.28, 0.5, 0.5)))]
                     + _wheels((0.38, -0.22, -0.38), 0.3) + _lights((-0.28, -0.22)),
    "bus": lambda: [("body", box_triangles((-0.49, -0.49, -0.42), (0.49, 0.49, 0.5))),
                    ("glass", box_triangles((-0.46, -0.5, 0.02), (0.44, 0.5, 0.36))),
                    ("glass", box_triangles((0.47, -0.45, -0.12), (0.5, 0.45, 0.40)))]
                   + _wheels((0.32, -0.28), 0.3) + _lights((-0.35, -0.28)),
    "trailer": lambda: [("cargo", box_triangles((-0.5, -0.5, -0.22), (0.34, 0.5, 0.5))),
                        ("metal", box_triangles((0.34, -0.05, -0.30), (0.5, 0.05, -0.22)))] + _wheels((-0.08, -0.22), 0.26),
    "caravan": lambda: [("caravan", box_triangles((-0.5, -0.49, -0.30), (0.40, 0.49, 0.5))),
                        ("caravan", box_triangles((0.40, -0.45, -0.30), (0.5, 0.45, 0.25))),
                        ("glass", box_triangles((-0.20, -0.5, 0.05), (0.10, 0.5, 0.30))),
                        ("metal", box_triangles((0.40, -0.05, -0.36), (0.5, 0.05, -0.30)))] + _wheels((-0.05,), 0.22),
    "cyclist": lambda: _two_wheeler("metal", -0.12) + _rider(-0.05),
    "motorcyclist": lambda: _two_wheeler("body", -0.16) + [("body", box_triangles((-0.1, -0.3, -0.3), (0.35, 0.3, -0.05)))]
                            + _rider(-0.1, -0.05),
    "bicycle": lambda: _two_wheeler("metal", 0.1) + [("metal", box_triangles((0.2, -0.5, 0.35), (0.3, 0.5, 0.5))),
                                                     ("trousers", box_triangles((-0.25, -0.15, 0.35), (-0.1, 0.15, 0.45)))],
    "motorcycle": lambda: _two_wheeler("body", 0.0) + [("body", box_triangles((-0.2, -0.4, -0.1), (0.35, 0.4, 0.3))),
                                                       ("trousers", box_triangles((-0.4, -0.25, 0.3), (0.05, 0.25, 0.42))),
                                                       ("metal", box_triangles((0.3, -0.5, 0.35), (0.38, 0.5, 0.5)))],
    "person": lambda: [("trousers", box_triangles((-0.5, -0.34, -0.5), (0.0, -0.04, -0.02))),
                       ("trousers", box_triangles((0.0, 0.04, -0.5), (0.5, 0.34, -0.02))),
                       ("clothing", box_triangles((-0.24, -0.5, -0.02), (0.24, 0.5, 0.36))),
                       ("skin", box_triangles((-0.2, -0.22, 0.36), (0.2, 0.22, 0.5)))],
    "pole": lambda: [("metal", prism_triangles((0, 0), (0.5, 0.5), (-0.5, 0.5)))],
    "lamp": lambda: [("metal", prism_triangles((-0.38, 0), (0.12, 0.3), (-0.5, 0.46))),
                     ("metal", box_triangles((-0.4, -0.12, 0.44), (0.5, 0.12, 0.5))),
                     ("lamp_glass", box_triangles((0.2, -0.5, 0.40), (0.5, 0.5, 0.45)))],
    "sign": lambda: [("sign", box_triangles((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)))],
    "traffic_light": lambda: [("metal", box_triangles((-0.5, -0.5, -0.5), (0.3, 0.5, 0.5))),
                              ("taillight", box_triangles((0.3, -0.25, 0.2), (0.5, 0.25, 0.4))),
                              ("headlight", box_triangles((0.3, -0.25, -0.1), (0.5, 0.25, 0.1))),
                              ("signal", box_triangles((0.3, -0.25, -0.4), (0.5, 0.25, -0.2)))],
    "bin": lambda: [("plastic", box_triangles((-0.5, -0.5, -0.5), (0.5, 0.5, 0.38))),
                    ("metal", box_triangles((-0.5, -0.5, 0.38), (0.5, 0.5, 0.5)))],
    "crate": lambda: [("cardboard", box_triangles((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)))],
    "vending": lambda: [("plastic", box_triangles((-0.5, -0.5, -0.5), (0.46, 0.5, 0.5))),
                        ("glass", box_triangles((0.46, -0.4, -0.05), (0.5, 0.4, 0.42)))],
    "building": lambda: [("facade", box_triangles((-0.5, -0.5, -0.5), (0.5, 0.5, 0.497))),
                         ("roof", box_triangles((-0.5, -0.5, 0.497), (0.5, 0.5, 0.5)))],
    "wall": lambda: [("wall", box_triangles((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)))],
    "ego": lambda: [("ego", box_triangles((-0.49, -0.48, -0.34), (0.49, 0.48, 0.10))),
                    ("glass", box_triangles((-0.30, -0.44, 0.10), (0.24, 0.44, 0.45))),
                    ("ego", box_triangles((-0.34, -0.45, 0.45), (0.30, 0.45, 0.5)))] + _wheels((0.30, -0.30)),
}


@lru_cache(maxsize=None)
def template(name: str) -> Template:
    """The mesh template called ``name`` (cached)."""
    parts = _TEMPLATES[name]()
    vertices = np.concatenate([tris for _, tris in parts], 0)
    material = np.concatenate([np.full(len(tris), MATERIAL_INDEX[m], np.int16) for m, tris in parts])
    vertices.setflags(write=False)
    material.setflags(write=False)
    return Template(vertices=vertices, material=material)
