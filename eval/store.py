"""Ground truth read directly from a nuScenes-format store (tables as JSON; the devkit is not imported).

Reproduces the devkit's ``load_gt_of_sample_tokens`` for a custom split (``<version>/splits.json``,
docs/store-format.md §3.4): samples in sample-table order, annotations in annotation-table order, category -> class
through the config's ``category_map`` (identity when empty), at most one attribute, the devkit's ``box_velocity``
(:func:`calibkit.store_rules.box_velocity`), ``num_pts`` = lidar + radar points, ego pose of the
key-frame ``LIDAR_TOP`` sample data, and ``static_object.bicycle_rack`` annotations as bike racks. The tables must
pass :func:`calibkit.store_rules.table_problems` (fields, links, path rule); the first problem is the error.
"""
from __future__ import annotations

import codecs
from pathlib import Path
from typing import Any

from calibkit.store_rules import PREDEFINED_SPLITS, TABLES, box_velocity, table_folder, table_problems
from eval.boxes import GroundTruth
from eval.config import EvalConfig
from eval.errors import EvalInputError
from eval.ingest import parse_ground_truth
from eval.jsonfile import read_json

BIKE_RACK_CATEGORY = "static_object.bicycle_rack"


def find_table_folder(root: Path) -> Path:
    """The folder holding ``sample.json``: ``root`` itself or its single version sub-folder."""
    try:
        return table_folder(root)
    except ValueError as error:
        raise EvalInputError(str(error)) from None


def _tables(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """The 13 tables of ``folder``; EvalInputError naming the first record that breaks the store rules."""
    tables = {name: read_json(folder / f"{name}.json", f"nuScenes table {name}") for name in TABLES}
    for name in TABLES:     # read, so present: the devkit's json.load refuses a byte-order mark, as check does
        with open(folder / f"{name}.json", "rb") as table:
            if table.read(3) == codecs.BOM_UTF8:
                raise EvalInputError(f"{folder / name}.json: nuScenes table {name} starts with a UTF-8 byte-order "
                                     "mark (BOM; the devkit's json.load refuses it)")
    problems = table_problems(folder, tables)
    if problems:
        raise EvalInputError(problems[0])
    return tables


def _split_scenes(path: Path, split: str, listed: list, known: set[str]) -> set[str]:
    """The scene names of a split: each a scene of scene.json, listed once (EvalInputError naming the first that is
    not)."""
    for k, name in enumerate(listed):
        if not isinstance(name, str) or name not in known:
            raise EvalInputError(f"{path}: field '{split}': {name!r} is not a scene name of scene.json")
        if name in listed[:k]:
            raise EvalInputError(f"{path}: field '{split}': scene {name!r} listed {listed.count(name)} times")
    return set(listed)


def load_store_ground_truth(root: str | Path, split: str, config: EvalConfig) -> GroundTruth:
    """GT of a custom split of a nuScenes store (``root`` = dataroot or its version folder)."""
    folder = find_table_folder(Path(root))
    if split in PREDEFINED_SPLITS:
        raise EvalInputError(f"{folder}: split {split!r} is a predefined nuScenes split (hard-coded scene lists in "
                             "the devkit); name the split in splits.json, e.g. 'kitti360_val'")
    splits = read_json(folder / "splits.json", "splits file")
    if not isinstance(splits, dict) or split not in splits or not isinstance(splits[split], list):
        raise EvalInputError(f"{folder / 'splits.json'}: field '{split}': missing or not a list of scene names")
    tables = _tables(folder)
    scenes = {s["token"]: s for s in tables["scene"]}
    scene_names = _split_scenes(folder / "splits.json", split, splits[split], {s["name"] for s in scenes.values()})
    samples = [s for s in tables["sample"] if scenes[s["scene_token"]]["name"] in scene_names]
    sample_time_s = {s["token"]: 1e-6 * s["timestamp"] for s in tables["sample"]}
    categories = {c["token"]: c["name"] for c in tables["category"]}
    instances = {i["token"]: categories[i["category_token"]] for i in tables["instance"]}
    attributes = {a["token"]: a["name"] for a in tables["attribute"]}
    poses = {p["token"]: p for p in tables["ego_pose"]}
    calibrated = {c["token"]: c["sensor_token"] for c in tables["calibrated_sensor"]}
    sensors = {s["token"]: s["channel"] for s in tables["sensor"]}
    lidar = {sd["sample_token"]: sd for sd in tables["sample_data"]
             if sd["is_key_frame"] and sensors[calibrated[sd["calibrated_sensor_token"]]] == "LIDAR_TOP"}
    annotations = {a["token"]: a for a in tables["sample_annotation"]}
    by_sample: dict[str, list[dict]] = {s["token"]: [] for s in samples}
    for annotation in annotations.values():
        if annotation["sample_token"] in by_sample:
            by_sample[annotation["sample_token"]].append(annotation)
    category_map = config.category_map or {c: c for c in config.class_names}
    results: dict[str, list] = {}
    ego_poses: dict[str, dict] = {}
    racks: dict[str, list] = {}
    for sample in samples:
        token = sample["token"]
        if token not in lidar:
            raise EvalInputError(f"{folder}: sample {token!r} has no key-frame LIDAR_TOP sample_data (its ego pose "
                                 "defines the evaluation distances)")
        pose = poses[lidar[token]["ego_pose_token"]]
        ego_poses[token] = {"translation": pose["translation"], "rotation": pose["rotation"]}
        boxes = []
        for annotation in by_sample[token]:
            category = instances[annotation["instance_token"]]
            if category == BIKE_RACK_CATEGORY:
                racks.setdefault(token, []).append({k: annotation[k] for k in ("translation", "size", "rotation")})
            name = category_map.get(category)
            if name is None:
                continue
            tokens = annotation["attribute_tokens"]
            if len(tokens) > 1:
                raise EvalInputError(f"{folder}: sample_annotation {annotation['token']!r}: field 'attribute_tokens':"
                                     " more than one attribute (the devkit refuses this)")
            boxes.append({"sample_token": token, "translation": annotation["translation"], "size": annotation["size"],
                          "rotation": annotation["rotation"],
                          "velocity": list(box_velocity(annotation, annotations, sample_time_s)[:2]),
                          "detection_name": name, "attribute_name": attributes[tokens[0]] if tokens else "",
                          "num_pts": annotation["num_lidar_pts"] + annotation["num_radar_pts"]})
        results[token] = boxes
    return parse_ground_truth({"results": results, "ego_poses": ego_poses, "bike_racks": racks}, config,
                              source=f"{folder} (split {split})")
