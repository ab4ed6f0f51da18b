"""Built-in evaluation profiles (docs/metrics.md §2, §14).

* ``nuscenes``: nuscenes-devkit 1.2.0 ``detection_cvpr_2019`` with its name-keyed rules turned into configuration
  (traffic_cone: no AOE/AVE/AAE; barrier: no AVE/AAE and yaw period π; bike-rack filter for bicycle/motorcycle).
* ``kitti360``: the GA-HF paper's 10 classes.  KITTI-360 has no attributes, so the headline NDS is NDS_4 (M without
  attr_err, mean_ap_weight 4).  The class ranges and per-class rules follow the FishBEVOD slots the classes come from
  (pole = traffic_cone slot, object = barrier slot, traffic_sign = FishBEVOD ``trafficsign``,
  docs/store-format.md §4.5); the paper does not publish them, so override them with ``--config`` where needed.
* ``fisheye3dod``: Fisheye3DOD's FDS protocol (weiyangdaren/Fisheye3DOD ``fisheye3dod_eval.py``): 6 capitalised
  classes, 48/48/48/48/36/42 m, M = ATE/ASE/AOE, mean_ap_weight 3, distance filter only.
* ``dur360bev``: car/cyclist/pedestrian, NDS₋ᵥ protocol (no velocity or attribute annotations); ranges are not
  published, nuScenes-like 50/40/40 m are used.
"""
from __future__ import annotations

import math

from calibkit.datasets import ATTRIBUTES, CLASSES
from eval.config import EvalConfig, validate_config
from eval.errors import EvalInputError

NUSCENES_ATTRIBUTES = ("pedestrian.moving", "pedestrian.sitting_lying_down", "pedestrian.standing", "cycle.with_rider",
                       "cycle.without_rider", "vehicle.moving", "vehicle.parked", "vehicle.stopped")
FISHBEVOD_ATTRIBUTES = ATTRIBUTES["kitti360"]
FISHEYE3DOD_ATTRIBUTES = ATTRIBUTES["fisheye3dod"]

NUSCENES_CATEGORY_MAP = {
    "movable_object.barrier": "barrier", "vehicle.bicycle": "bicycle", "vehicle.bus.bendy": "bus",
    "vehicle.bus.rigid": "bus", "vehicle.car": "car", "vehicle.construction": "construction_vehicle",
    "vehicle.motorcycle": "motorcycle", "human.pedestrian.adult": "pedestrian", "human.pedestrian.child": "pedestrian",
    "human.pedestrian.construction_worker": "pedestrian", "human.pedestrian.police_officer": "pedestrian",
    "movable_object.trafficcone": "traffic_cone", "vehicle.trailer": "trailer", "vehicle.truck": "truck",
}
"""The devkit's ``category_to_detection_name`` (other categories are not evaluated)."""

_THRESHOLDS = (0.5, 1.0, 2.0, 4.0)
_NO_ORIENTATION = ("attr_err", "vel_err", "orient_err")
_NO_MOTION = ("attr_err", "vel_err")


def _nuscenes() -> EvalConfig:
    return EvalConfig(
        name="nuscenes",
        class_range={"car": 50, "truck": 50, "bus": 50, "trailer": 50, "construction_vehicle": 50, "pedestrian": 40,
                     "motorcycle": 40, "bicycle": 40, "traffic_cone": 30, "barrier": 30},
        dist_ths=_THRESHOLDS, dist_th_tp=2.0, min_recall=0.1, min_precision=0.1, max_boxes_per_sample=500,
        mean_ap_weight=5,
        tp_metrics=("trans_err", "scale_err", "orient_err", "vel_err", "attr_err"),
        attribute_names=NUSCENES_ATTRIBUTES,
        nan_metrics={"traffic_cone": _NO_ORIENTATION, "barrier": _NO_MOTION},
        yaw_periods={"barrier": math.pi},
        point_filter=True,
        bike_rack_classes=("bicycle", "motorcycle"),
        category_map=dict(NUSCENES_CATEGORY_MAP),
    )


def _kitti360() -> EvalConfig:
    return EvalConfig(
        name="kitti360",
        class_range=dict(zip(CLASSES["kitti360"], (50, 50, 50, 50, 40, 40, 40, 30, 30, 40))),
        dist_ths=_THRESHOLDS, dist_th_tp=2.0, min_recall=0.1, min_precision=0.1, max_boxes_per_sample=500,
        mean_ap_weight=4,
        tp_metrics=("trans_err", "scale_err", "orient_err", "vel_err"),
        attribute_names=FISHBEVOD_ATTRIBUTES,
        nan_metrics={"pole": _NO_ORIENTATION, "object": _NO_MOTION, "traffic_sign": _NO_ORIENTATION},
        yaw_periods={"object": math.pi},
        point_filter=True,
        bike_rack_classes=("bicycle", "motorcycle"),
    )


def _fisheye3dod() -> EvalConfig:
    return EvalConfig(
        name="fisheye3dod",
        class_range=dict(zip(CLASSES["fisheye3dod"], (48, 48, 48, 48, 36, 42))),
        dist_ths=_THRESHOLDS, dist_th_tp=2.0, min_recall=0.1, min_precision=0.1,
        # Fisheye3DOD declares 50 but never enforces it; the devkit's 500 keeps its submissions valid.
        max_boxes_per_sample=500,
        mean_ap_weight=3,
        tp_metrics=("trans_err", "scale_err", "orient_err"),
        attribute_names=FISHEYE3DOD_ATTRIBUTES,
        point_filter=False,
    )


def _dur360bev() -> EvalConfig:
    return EvalConfig(
        name="dur360bev",
        class_range=dict(zip(CLASSES["dur360bev"], (50, 40, 40))),
        dist_ths=_THRESHOLDS, dist_th_tp=2.0, min_recall=0.1, min_precision=0.1, max_boxes_per_sample=500,
        mean_ap_weight=3,
        tp_metrics=("trans_err", "scale_err", "orient_err"),
        point_filter=True,
    )


_BUILDERS = {"nuscenes": _nuscenes, "kitti360": _kitti360, "fisheye3dod": _fisheye3dod, "dur360bev": _dur360bev}
PRESET_NAMES = tuple(_BUILDERS)

PRIMARY_METRIC = {"nuscenes": "NDS_5", "kitti360": "NDS_4", "fisheye3dod": "NDS_3", "dur360bev": "NDS_3"}
"""The ranking metric of each dataset (docs/metrics.md §16)."""


def preset(name: str) -> EvalConfig:
    """The named built-in configuration; raises :class:`EvalInputError` for an unknown name."""
    if name not in _BUILDERS:
        raise EvalInputError(f"unknown preset {name!r}; choose one of {', '.join(PRESET_NAMES)}")
    config = _BUILDERS[name]()
    validate_config(config, f"preset {name}")
    return config
