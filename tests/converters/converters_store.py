"""Helpers of the converter tests: read a store's tables, frames of its records, the devkit oracle's verdict."""
from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
from devkit_oracle import run_oracle
from pyquaternion import Quaternion

ORACLE = Path(__file__).parent / "oracle" / "devkit_store_check.py"


def tables(store: Path, version: str) -> dict:
    return {p.stem: json.loads(p.read_text()) for p in (store / version).glob("*.json")}


def records_of(t: dict, channel: str) -> dict:
    """sample token -> (sample_data, ego_pose, calibrated_sensor) of ``channel``."""
    sensors = {s["token"]: s["channel"] for s in t["sensor"]}
    calibrated = {c["token"]: c for c in t["calibrated_sensor"]}
    poses = {p["token"]: p for p in t["ego_pose"]}
    out = {}
    for sd in t["sample_data"]:
        cs = calibrated[sd["calibrated_sensor_token"]]
        if sensors[cs["sensor_token"]] == channel:
            out[sd["sample_token"]] = (sd, poses[sd["ego_pose_token"]], cs)
    return out


def to_sensor(point, rotation, pose, calibration):
    """Global point and rotation [w, x, y, z] -> sensor frame through ego_pose and calibrated_sensor."""
    q_ego, q_cs = Quaternion(pose["rotation"]), Quaternion(calibration["rotation"])
    in_ego = q_ego.inverse.rotate(np.array(point, dtype=np.float64) - pose["translation"])
    in_sensor = q_cs.inverse.rotate(in_ego - np.array(calibration["translation"]))
    return in_sensor, q_cs.inverse * q_ego.inverse * Quaternion(rotation)


def ground_truth_submission(t: dict, split: str, min_points: int, ranges: dict) -> dict:
    """The store's boxes of ``split`` with at least ``min_points`` LiDAR points and within the class range of the
    ego (the boxes both evaluators keep) as a detection submission."""
    categories = {c["token"]: c["name"] for c in t["category"]}
    instance_class = {i["token"]: categories[i["category_token"]] for i in t["instance"]}
    scenes = {s["token"] for s in t["scene"] if s["name"] in t["splits"][split]}
    results = {s["token"]: [] for s in t["sample"] if s["scene_token"] in scenes}
    ego = {token: np.array(pose["translation"][:2]) for token, (_, pose, _) in records_of(t, "LIDAR_TOP").items()}
    for a in t["sample_annotation"]:
        if a["sample_token"] not in results:
            continue
        name = instance_class[a["instance_token"]]
        if a["num_lidar_pts"] >= min_points and \
                np.linalg.norm(np.array(a["translation"][:2]) - ego[a["sample_token"]]) < ranges[name]:
            results[a["sample_token"]].append({
                "sample_token": a["sample_token"], "translation": a["translation"], "size": a["size"],
                "rotation": a["rotation"], "velocity": [0.0, 0.0], "detection_name": name,
                "detection_score": 1.0, "attribute_name": ""})
    return {"meta": {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False,
                     "use_external": False}, "results": results}


def present_classes(submission: dict) -> list[str]:
    return sorted({b["detection_name"] for boxes in submission["results"].values() for b in boxes})


def devkit_verdict(store: Path, version: str, split: str, submission: dict, ranges: dict, attributes) -> dict:
    """The stock devkit loads the store and evaluates ``submission`` on ``split`` with the classes it contains."""
    classes = present_classes(submission)
    config = {"class_range": {c: ranges[c] for c in classes}, "dist_fcn": "center_distance",
              "dist_ths": [0.5, 1.0, 2.0, 4.0], "dist_th_tp": 2.0, "min_recall": 0.1, "min_precision": 0.1,
              "max_boxes_per_sample": 500, "mean_ap_weight": 5}
    return run_oracle(ORACLE, {"dataroot": str(store), "version": version, "split": split, "classes": classes,
                               "attributes": list(attributes), "config": config, "submission": submission})


class PlainDataUnpickler(pickle.Unpickler):
    """Loads plain containers, numbers, strings and numpy values only: any other class or function reference is
    refused, which also shows the info files need no code of ours to load."""

    ALLOWED = {("numpy._core.multiarray", "scalar"), ("numpy._core.multiarray", "_reconstruct"),
               ("numpy", "dtype"), ("numpy", "ndarray")}

    def find_class(self, module, name):
        if (module, name) not in self.ALLOWED:
            raise pickle.UnpicklingError(f"the info file references {module}.{name}")
        return super().find_class(module, name)
