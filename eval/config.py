"""Evaluation configuration: the devkit's ``DetectionConfig`` fields plus the rules the devkit keys on class names.

A configuration file is the devkit's own JSON format (``class_range``, ``dist_fcn``, ``dist_ths``, ``dist_th_tp``,
``min_recall``, ``min_precision``, ``max_boxes_per_sample``, ``mean_ap_weight``) optionally extended with
``tp_metrics``, ``attribute_names``, ``nan_metrics`` ({class: [metric, ...]}), ``yaw_periods`` ({class: radians}),
``point_filter``, ``bike_rack_classes``, ``nds_variants`` ({name: [metric, ...]}), ``quaternion_tolerance`` and
``category_map`` ({store category name: class}, used when GT comes from a nuScenes store; empty = identity).
Any subset of keys may be given; the others come from the base preset.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from eval.errors import EvalInputError

TP_METRIC_NAMES = ("trans_err", "scale_err", "orient_err", "vel_err", "attr_err")
"""Every TP error the evaluator computes, in the devkit's order."""

TP_METRIC_LABELS = {"trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE",
                    "attr_err": "mAAE"}

DEFAULT_NDS_VARIANTS = {
    "NDS_5": TP_METRIC_NAMES,
    "NDS_4": ("trans_err", "scale_err", "orient_err", "vel_err"),
    "NDS_3": ("trans_err", "scale_err", "orient_err"),
}
"""NDS_k = (k·mAP + Σ_{m∈S_k} (1 − min(1, mTP_m))) / (2k): nuScenes (k=5), KITTI-360 without mAAE (k=4),
NDS₋ᵥ = Fisheye3DOD's FDS (k=3)."""

DEVKIT_KEYS = ("class_range", "dist_fcn", "dist_ths", "dist_th_tp", "min_recall", "min_precision",
               "max_boxes_per_sample", "mean_ap_weight")
EXTENSION_KEYS = ("tp_metrics", "attribute_names", "nan_metrics", "yaw_periods", "point_filter", "bike_rack_classes",
                  "nds_variants", "quaternion_tolerance", "category_map", "name")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Everything that defines the numbers.  ``class_range`` key order is the class order C of the devkit."""

    name: str
    class_range: dict[str, float]
    dist_ths: tuple[float, ...]
    dist_th_tp: float
    min_recall: float
    min_precision: float
    max_boxes_per_sample: int
    mean_ap_weight: float
    tp_metrics: tuple[str, ...] = TP_METRIC_NAMES
    attribute_names: tuple[str, ...] = ()
    nan_metrics: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    yaw_periods: dict[str, float] = dataclasses.field(default_factory=dict)
    point_filter: bool = True
    bike_rack_classes: tuple[str, ...] = ()
    nds_variants: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=lambda: dict(DEFAULT_NDS_VARIANTS))
    quaternion_tolerance: float = 1e-3
    category_map: dict[str, str] = dataclasses.field(default_factory=dict)
    dist_fcn: str = "center_distance"

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(self.class_range)

    @property
    def first_grid_index(self) -> int:
        """i0 = round(100·min_recall) + 1 (Python rounding, ties to even)."""
        return round(100 * self.min_recall) + 1

    def yaw_period(self, class_name: str) -> float:
        return self.yaw_periods.get(class_name, 2 * math.pi)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: the devkit's ``cfg`` keys first, then the extensions."""
        return {
            "class_range": dict(self.class_range),
            "dist_fcn": self.dist_fcn,
            "dist_ths": list(self.dist_ths),
            "dist_th_tp": self.dist_th_tp,
            "min_recall": self.min_recall,
            "min_precision": self.min_precision,
            "max_boxes_per_sample": self.max_boxes_per_sample,
            "mean_ap_weight": self.mean_ap_weight,
            "name": self.name,
            "tp_metrics": list(self.tp_metrics),
            "attribute_names": list(self.attribute_names),
            "nan_metrics": {c: list(m) for c, m in self.nan_metrics.items()},
            "yaw_periods": dict(self.yaw_periods),
            "point_filter": self.point_filter,
            "bike_rack_classes": list(self.bike_rack_classes),
            "nds_variants": {n: list(m) for n, m in self.nds_variants.items()},
            "quaternion_tolerance": self.quaternion_tolerance,
            "category_map": dict(self.category_map),
        }


def _fail(source: str, field: str, problem: str) -> EvalInputError:
    return EvalInputError(f"{source}: field '{field}': {problem}")


def _number(value: Any, source: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, field, f"must be a finite number, got {value!r}")
    return value


def _metric_list(value: Any, source: str, field: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(m, str) for m in value):
        raise _fail(source, field, "must be a list of TP metric names")
    unknown = [m for m in value if m not in TP_METRIC_NAMES]
    if unknown:
        raise _fail(source, field, f"unknown TP metric(s) {unknown}; known: {list(TP_METRIC_NAMES)}")
    if len(set(value)) != len(value):
        raise _fail(source, field, "lists a metric twice")
    return tuple(value)


def _string_list(value: Any, source: str, field: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _fail(source, field, "must be a list of strings")
    return tuple(value)


def config_from_dict(content: Mapping[str, Any], base: EvalConfig, source: str = "config") -> EvalConfig:
    """Overlay ``content`` (devkit config format plus extensions) on ``base`` and validate the result."""
    if not isinstance(content, Mapping):
        raise EvalInputError(f"{source}: must be a JSON object")
    unknown = [k for k in content if k not in DEVKIT_KEYS + EXTENSION_KEYS]
    if unknown:
        raise _fail(source, unknown[0], f"unknown configuration key; known keys: {list(DEVKIT_KEYS + EXTENSION_KEYS)}")
    fields = dataclasses.asdict(base)
    if "name" in content:
        if not isinstance(content["name"], str):
            raise _fail(source, "name", "must be a string")
        fields["name"] = content["name"]
    if "class_range" in content:
        ranges = content["class_range"]
        if not isinstance(ranges, Mapping) or not ranges:
            raise _fail(source, "class_range", "must be a non-empty object {class: range_m}")
        for cls, rng in ranges.items():
            if _number(rng, source, f"class_range.{cls}") <= 0:
                raise _fail(source, f"class_range.{cls}", "must be > 0")
        fields["class_range"] = dict(ranges)
        fields["nan_metrics"] = {c: m for c, m in fields["nan_metrics"].items() if c in ranges}
        fields["yaw_periods"] = {c: p for c, p in fields["yaw_periods"].items() if c in ranges}
        fields["bike_rack_classes"] = tuple(c for c in fields["bike_rack_classes"] if c in ranges)
        fields["category_map"] = {k: c for k, c in fields["category_map"].items() if c in ranges}
    if "dist_fcn" in content and content["dist_fcn"] != "center_distance":
        raise _fail(source, "dist_fcn", f"only 'center_distance' is supported, got {content['dist_fcn']!r}")
    if "dist_ths" in content:
        ths = content["dist_ths"]
        if not isinstance(ths, list) or not ths:
            raise _fail(source, "dist_ths", "must be a non-empty list of numbers")
        fields["dist_ths"] = tuple(_number(t, source, "dist_ths") for t in ths)
        if len(set(fields["dist_ths"])) < len(ths):
            raise _fail(source, "dist_ths", f"a threshold listed twice in {list(fields['dist_ths'])}")
    for key in ("dist_th_tp", "min_recall", "min_precision", "mean_ap_weight", "quaternion_tolerance"):
        if key in content:
            fields[key] = _number(content[key], source, key)
    if "max_boxes_per_sample" in content:
        value = content["max_boxes_per_sample"]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise _fail(source, "max_boxes_per_sample", f"must be a positive integer, got {value!r}")
        fields["max_boxes_per_sample"] = value
    if "tp_metrics" in content:
        fields["tp_metrics"] = _metric_list(content["tp_metrics"], source, "tp_metrics")
    if "attribute_names" in content:
        fields["attribute_names"] = _string_list(content["attribute_names"], source, "attribute_names")
    if "bike_rack_classes" in content:
        fields["bike_rack_classes"] = _string_list(content["bike_rack_classes"], source, "bike_rack_classes")
    if "point_filter" in content:
        if not isinstance(content["point_filter"], bool):
            raise _fail(source, "point_filter", "must be true or false")
        fields["point_filter"] = content["point_filter"]
    if "nan_metrics" in content:
        table = content["nan_metrics"]
        if not isinstance(table, Mapping):
            raise _fail(source, "nan_metrics", "must be an object {class: [metric, ...]}")
        fields["nan_metrics"] = {c: _metric_list(m, source, f"nan_metrics.{c}") for c, m in table.items()}
    if "yaw_periods" in content:
        table = content["yaw_periods"]
        if not isinstance(table, Mapping):
            raise _fail(source, "yaw_periods", "must be an object {class: period_rad}")
        fields["yaw_periods"] = {c: _number(p, source, f"yaw_periods.{c}") for c, p in table.items()}
    if "nds_variants" in content:
        table = content["nds_variants"]
        if not isinstance(table, Mapping) or not table:
            raise _fail(source, "nds_variants", "must be a non-empty object {name: [metric, ...]}")
        fields["nds_variants"] = {n: _metric_list(m, source, f"nds_variants.{n}") for n, m in table.items()}
    if "category_map" in content:
        table = content["category_map"]
        if not isinstance(table, Mapping) or not all(isinstance(v, str) for v in table.values()):
            raise _fail(source, "category_map", "must be an object {category_name: class}")
        fields["category_map"] = dict(table)
    config = EvalConfig(**fields)
    validate_config(config, source)
    return config


def validate_config(config: EvalConfig, source: str = "config") -> None:
    """Raise :class:`EvalInputError` for inconsistent settings (the devkit's assertions and ours)."""
    if config.dist_th_tp not in config.dist_ths:
        raise _fail(source, "dist_th_tp", f"{config.dist_th_tp} is not one of dist_ths {list(config.dist_ths)}")
    if any(t <= 0 for t in config.dist_ths):
        raise _fail(source, "dist_ths", "thresholds must be > 0")
    if not 0 <= config.min_precision < 1:
        raise _fail(source, "min_precision", "must satisfy 0 <= min_precision < 1")
    if not 0 <= config.min_recall <= 1:
        raise _fail(source, "min_recall", "must satisfy 0 <= min_recall <= 1")
    if config.mean_ap_weight < 0:
        raise _fail(source, "mean_ap_weight", "must be >= 0")
    if config.quaternion_tolerance <= 0:
        raise _fail(source, "quaternion_tolerance", "must be > 0")
    if not config.tp_metrics:
        raise _fail(source, "tp_metrics", "must list at least one TP metric")
    classes = set(config.class_range)
    for field, table in (("nan_metrics", config.nan_metrics), ("yaw_periods", config.yaw_periods)):
        stray = [c for c in table if c not in classes]
        if stray:
            raise _fail(source, f"{field}.{stray[0]}", "is not a class of class_range")
    if any(p <= 0 for p in config.yaw_periods.values()):
        raise _fail(source, "yaw_periods", "periods must be > 0")
    stray = [c for c in config.bike_rack_classes if c not in classes]
    if stray:
        raise _fail(source, "bike_rack_classes", f"{stray[0]!r} is not a class of class_range")
    stray = [c for c in config.category_map.values() if c not in classes]
    if stray:
        raise _fail(source, "category_map", f"maps to {stray[0]!r}, which is not a class of class_range")
    if "" in config.attribute_names:
        raise _fail(source, "attribute_names", "'' is implicit (no attribute) and must not be listed")


def load_config(path: str | Path, base: EvalConfig) -> EvalConfig:
    """Read a JSON configuration file and overlay it on ``base``."""
    from eval.jsonfile import read_json

    content = read_json(path, "configuration")   # a repeated key, bad UTF-8 or deep nesting: one-line errors
    return config_from_dict(content, base, source=str(path))
