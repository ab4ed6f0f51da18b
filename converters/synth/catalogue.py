"""The object classes of the simulated world and how each dataset labels them.

One row per world object kind: realistic size distribution (length, width, height in metres, normal with the given
standard deviation, clipped to +-2 sigma), where it is placed, whether it moves, its mesh template and its label in
KITTI-360 (label name of ``kitti360scripts.helpers.labels``; a kind can yield several KITTI-360 boxes, e.g. a cyclist
is a ``bicycle`` box plus a ``rider`` box), Dur360BEV (``labels/`` Type) and Fisheye3DOD (``class``).
"""
from __future__ import annotations

from dataclasses import dataclass

# KITTI-360 label name -> (id, kittiId), from the official label table (kitti360scripts helpers/labels.py).
KITTI360_LABEL_IDS = {
    "person": (24, 19), "rider": (25, 20), "car": (26, 13), "truck": (27, 14), "bus": (28, 34), "caravan": (29, 16),
    "trailer": (30, 15), "train": (31, 33), "motorcycle": (32, 17), "bicycle": (33, 18), "pole": (17, 21),
    "smallpole": (37, 22), "traffic light": (19, 23), "traffic sign": (20, 24), "lamp": (38, 25),
    "trash bin": (39, 26), "vending machine": (40, 27), "box": (41, 28), "building": (11, 11),
}

# Dur360BEV has no public cyclist Type; the GA-HF paper evaluates a cyclist class, so the replica writes "Cyclist"
# [inferred] (the official loader ignores Types it does not know).
DUR360BEV_CYCLIST_TYPE = "Cyclist"


@dataclass(frozen=True)
class KittiPart:
    """One KITTI-360 box of a kind: label and its vertical extent as fractions of the object's height."""

    label: str
    z_from: float = 0.0
    z_to: float = 1.0
    length_fraction: float = 1.0


@dataclass(frozen=True)
class Kind:
    name: str
    size_mean: tuple[float, float, float]
    size_std: tuple[float, float, float]
    template: str            # mesh template in converters.synth.meshes
    placement: str           # "lane", "bike_lane", "parking", "sidewalk", "kerbside"
    moving: bool             # moves along the road (False: static)
    kitti360: tuple[KittiPart, ...]
    dur360bev: str | None
    fisheye3dod: str | None
    palette: str             # colour palette of the instance colour ("vehicle", "clothing", ...)
    elevation: float = 0.0   # height of the box bottom above its support surface (traffic signs)


def _k(*labels: str) -> tuple[KittiPart, ...]:
    return tuple(KittiPart(label) for label in labels)


KINDS: dict[str, Kind] = {kind.name: kind for kind in [
    Kind("car", (4.45, 1.80, 1.50), (0.35, 0.08, 0.10), "car", "lane", True, _k("car"), "Car", "Car", "vehicle"),
    Kind("parked_car", (4.40, 1.79, 1.48), (0.35, 0.08, 0.10), "car", "parking", False, _k("car"), "Car", "Car", "vehicle"),
    Kind("van", (5.10, 2.00, 2.10), (0.30, 0.08, 0.15), "van", "parking", False, _k("car"), "Car", "Van", "vehicle"),
    Kind("moving_van", (5.10, 2.00, 2.10), (0.30, 0.08, 0.15), "van", "lane", True, _k("car"), "Car", "Van", "vehicle"),
    Kind("truck", (8.50, 2.50, 3.30), (1.20, 0.06, 0.25), "truck", "lane", True, _k("truck"), "Truck", "Truck", "truck"),
    Kind("bus", (12.0, 2.55, 3.10), (0.60, 0.03, 0.10), "bus", "lane", True, _k("bus"), "Bus", "Bus", "bus"),
    Kind("trailer", (6.50, 2.40, 2.80), (1.00, 0.08, 0.25), "trailer", "parking", False, _k("trailer"), "Truck", None, "truck"),
    Kind("caravan", (6.20, 2.30, 2.60), (0.60, 0.06, 0.15), "caravan", "parking", False, _k("caravan"), None, None, "caravan"),
    Kind("cyclist", (1.80, 0.65, 1.75), (0.08, 0.05, 0.08), "cyclist", "bike_lane", True,
         (KittiPart("bicycle", 0.0, 0.62), KittiPart("rider", 0.18, 1.0, 0.5)), DUR360BEV_CYCLIST_TYPE, "Cyclist", "clothing"),
    Kind("motorcyclist", (2.10, 0.85, 1.65), (0.12, 0.06, 0.08), "motorcyclist", "lane", True,
         (KittiPart("motorcycle", 0.0, 0.72), KittiPart("rider", 0.2, 1.0, 0.5)), DUR360BEV_CYCLIST_TYPE, "Cyclist", "vehicle"),
    Kind("bicycle", (1.75, 0.60, 1.05), (0.08, 0.05, 0.05), "bicycle", "sidewalk", False, _k("bicycle"), None, None, "vehicle"),
    Kind("motorcycle", (2.10, 0.80, 1.25), (0.12, 0.06, 0.08), "motorcycle", "kerbside", False, _k("motorcycle"), None, None, "vehicle"),
    Kind("pedestrian", (0.62, 0.62, 1.72), (0.08, 0.08, 0.09), "person", "sidewalk", True, _k("person"), "Pedestrian", "Pedestrian", "clothing"),
    Kind("standing_person", (0.60, 0.60, 1.70), (0.08, 0.08, 0.09), "person", "sidewalk", False, _k("person"), "Pedestrian", "Pedestrian", "clothing"),
    Kind("pole", (0.22, 0.22, 6.50), (0.03, 0.03, 1.20), "pole", "kerbside", False, _k("pole"), None, None, "metal"),
    Kind("smallpole", (0.09, 0.09, 2.30), (0.01, 0.01, 0.25), "pole", "kerbside", False, _k("smallpole"), None, None, "metal"),
    Kind("lamp", (0.9, 0.35, 5.80), (0.10, 0.04, 0.60), "lamp", "kerbside", False, _k("lamp"), None, None, "metal"),
    Kind("traffic_sign", (0.06, 0.70, 0.70), (0.01, 0.08, 0.08), "sign", "kerbside", False, _k("traffic sign"), None, None, "sign",
         elevation=1.9),
    Kind("traffic_light", (0.30, 0.35, 0.95), (0.02, 0.03, 0.05), "traffic_light", "kerbside", False, _k("traffic light"), None, None,
         "metal", elevation=2.4),
    Kind("trash_bin", (0.65, 0.60, 1.05), (0.08, 0.06, 0.08), "bin", "sidewalk", False, _k("trash bin"), None, None, "plastic"),
    Kind("box", (0.80, 0.70, 0.70), (0.15, 0.12, 0.12), "crate", "sidewalk", False, _k("box"), None, None, "cardboard"),
    Kind("vending_machine", (0.90, 0.80, 1.85), (0.05, 0.05, 0.05), "vending", "sidewalk", False, _k("vending machine"), None, None,
         "plastic"),
]}

# Expected number of objects of each kind per 100 m of road (both sides together).
DENSITY_PER_100M = {
    "car": 1.0, "parked_car": 12.0, "van": 1.5, "moving_van": 0.6, "truck": 0.6, "bus": 0.4, "trailer": 0.5,
    "caravan": 0.4, "cyclist": 1.2, "motorcyclist": 0.5, "bicycle": 1.5, "motorcycle": 0.6, "pedestrian": 6.0,
    "standing_person": 2.0, "pole": 4.0, "smallpole": 3.0, "lamp": 3.0, "traffic_sign": 2.0, "traffic_light": 0.5,
    "trash_bin": 2.5, "box": 1.0, "vending_machine": 0.4,
}
