"""``convertkit check STORE [--version NAME]``: validate a nuScenes v1.0 store and print a summary.

Checks every record's fields, every table link the devkit relies on and the store path rule of ``filename``
(:mod:`calibkit.store_rules`, docs/store-format.md §2.1-§2.3), the sensor files (present; LIDAR_TOP a non-empty whole
number of finite 5-float points; PNG/JPEG sizes equal the record's and the file whole, not truncated), the project's
frame conventions (unit quaternions, z-up ego poses and LiDAR, camera records with a loadable ``camera_model`` and a
finite 3x3 ``camera_intrinsic``, docs/store-format.md §3.1-§3.3; camera sample_data as large as the model's image or
its ``image_crop`` window) and the custom splits (§3.4: scene names of scene.json, each listed once per split). Exit code 0 when valid, 1 with one line per problem otherwise,
2 for an unreadable store.
"""
from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np
from pyquaternion import Quaternion

import calibkit
from calibkit.cli_support import UserError
from calibkit.store_rules import PREDEFINED_SPLITS, is_record_list, read_store_json, table_folder, table_problems
from converters.image_files import image_size, is_whole
from converters.nuscenes_store import TABLES

UNIT_TOLERANCE = 1e-6
MIN_UP = 0.9          # z-axis of ego and LiDAR frames: cos of the largest tilt from the global z (≈ 26°)
MAX_PROBLEMS_SHOWN = 50


def register(subparsers) -> None:
    parser = subparsers.add_parser("check", help="validate a nuScenes store and print a summary",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path, help="store root (dataroot)")
    parser.add_argument("--version", help="version folder (default: the only one)")
    parser.set_defaults(func=run)


def version_folder(store: Path, version: str | None) -> Path:
    try:
        return table_folder(store, version)
    except ValueError as error:
        raise UserError(str(error)) from None


def load_tables(folder: Path) -> dict[str, list[dict]]:
    tables = {}
    for name in TABLES:
        path = folder / f"{name}.json"
        try:
            rows = read_store_json(path, "table")
        except ValueError as error:
            raise UserError(str(error)) from None
        if not is_record_list(rows):
            raise UserError(f"{path}: must be a list of records with a string 'token'")
        tables[name] = rows
    return tables


def is_finite_matrix(value, shape: tuple[int, ...]) -> bool:
    """Whether ``value`` (JSON) is a nested list of finite numbers of ``shape``."""
    try:
        matrix = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return matrix.shape == shape and bool(np.all(np.isfinite(matrix))) and \
        not any(isinstance(v, (bool, str)) for row in value for v in row)


def stored_size(cs: dict) -> tuple[int, int] | None:
    """(width, height) of a camera's stored images: its ``image_crop`` window (``--images crop``) or the model's
    image; None for a malformed crop record."""
    model = cs["camera_model"]
    crop = model.get("image_crop")
    if crop is None:
        return model.get("width"), model.get("height")
    try:
        (width, height), (x0, y0, w, h) = crop["source_size"], crop["window"]
    except (KeyError, TypeError, ValueError):
        return None
    fits = [width, height] == [model.get("width"), model.get("height")] and \
        all(isinstance(v, int) for v in (x0, y0, w, h)) and 0 <= x0 and 0 <= y0 and w > 0 and h > 0 and \
        x0 + w <= width and y0 + h <= height
    return (w, h) if fits else None


class Checker:
    """Collects problems as one-line messages naming table, record and field."""

    def __init__(self, store: Path, folder: Path, tables: dict[str, list[dict]]):
        self.store, self.folder, self.t = store, folder, tables
        self.index = {name: {r["token"]: r for r in rows} for name, rows in tables.items()}
        self.problems: list[str] = []

    def problem(self, table: str, token: str, field: str, message: str) -> None:
        self.problems.append(f"{self.folder / (table + '.json')}: record {token}: field '{field}': {message}")

    def ref(self, table: str, row: dict, field: str, target: str, allow_empty: bool = False) -> dict | None:
        value = row.get(field)
        if allow_empty and value == "":
            return None
        if value not in self.index[target]:
            self.problem(table, row["token"], field, f"{value!r} is not a {target} token")
            return None
        return self.index[target][value]

    def quaternion(self, table: str, row: dict, field: str = "rotation") -> Quaternion | None:
        value = np.asarray(row.get(field, []), dtype=np.float64)
        if value.shape != (4,) or not np.all(np.isfinite(value)) or abs(np.linalg.norm(value) - 1) > UNIT_TOLERANCE:
            self.problem(table, row["token"], field, "expected a unit quaternion [w, x, y, z]")
            return None
        return Quaternion(value)

    def chain(self, table: str, rows: list[dict], what: str) -> None:
        """``rows`` (in order) must be linked by prev/next with '' at both ends."""
        for k, row in enumerate(rows):
            expected_prev = rows[k - 1]["token"] if k else ""
            expected_next = rows[k + 1]["token"] if k + 1 < len(rows) else ""
            if row.get("prev") != expected_prev or row.get("next") != expected_next:
                self.problem(table, row["token"], "prev/next", f"breaks the chain of {what}")

    def run(self) -> None:
        """Every check; those of the links, files and conventions only once every record has its fields and
        every reference resolves (they rely on both)."""
        self.problems += table_problems(self.folder, self.t)
        if self.problems:
            return
        self.check_logs_and_maps()
        self.check_sensors()
        self.check_scenes()
        self.check_sample_data()
        self.check_annotations()
        self.check_splits()

    def check_logs_and_maps(self) -> None:
        covered = {t for m in self.t["map"] for t in m.get("log_tokens", [])}
        if not self.t["map"]:
            self.problems.append(f"{self.folder / 'map.json'}: no map record (the devkit needs map[0])")
        for log in self.t["log"]:
            if log["token"] not in covered:
                self.problem("log", log["token"], "token", "not in any map's log_tokens")
        for record in self.t["map"]:
            if not (self.store / record.get("filename", "")).is_file():
                self.problem("map", record["token"], "filename", f"{self.store / record.get('filename', '')} missing")

    def check_sensors(self) -> None:
        for cs in self.t["calibrated_sensor"]:
            sensor = self.ref("calibrated_sensor", cs, "sensor_token", "sensor")
            rotation = self.quaternion("calibrated_sensor", cs)
            if sensor is None or rotation is None:
                continue
            if sensor["modality"] == "lidar" and rotation.rotation_matrix[2, 2] < MIN_UP:
                self.problem("calibrated_sensor", cs["token"], "rotation",
                             "LiDAR z-axis is not up (docs/store-format.md §3.1)")
            if sensor["modality"] == "camera":
                if not is_finite_matrix(cs.get("camera_intrinsic"), (3, 3)):
                    self.problem("calibrated_sensor", cs["token"], "camera_intrinsic",
                                 "expected a 3x3 matrix of finite numbers")
                try:
                    calibkit.camera_from_dict(cs["camera_model"])
                except (KeyError, TypeError, calibkit.CalibrationError) as error:
                    self.problem("calibrated_sensor", cs["token"], "camera_model", f"not a calibkit camera ({error})")
                    continue
                if stored_size(cs) is None:
                    self.problem("calibrated_sensor", cs["token"], "camera_model.image_crop",
                                 "expected source_size = the model's [width, height] and a window [x0, y0, w, h] "
                                 "inside it")

    def check_scenes(self) -> None:
        per_scene: dict[str, list[dict]] = {}
        for sample in self.t["sample"]:
            if self.ref("sample", sample, "scene_token", "scene"):
                per_scene.setdefault(sample["scene_token"], []).append(sample)
        for scene in self.t["scene"]:
            self.ref("scene", scene, "log_token", "log")
            samples = sorted(per_scene.get(scene["token"], []), key=lambda s: s["timestamp"])
            if not samples:
                self.problem("scene", scene["token"], "first_sample_token", "scene without samples")
                continue
            self.chain("sample", samples, f"scene {scene['name']}")
            if (scene.get("first_sample_token"), scene.get("last_sample_token"), scene.get("nbr_samples")) != \
                    (samples[0]["token"], samples[-1]["token"], len(samples)):
                self.problem("scene", scene["token"], "first/last_sample_token, nbr_samples",
                             "do not match its samples")

    def check_sample_data(self) -> None:
        channel_of = {cs["token"]: self.index["sensor"].get(cs["sensor_token"], {}).get("channel")
                      for cs in self.t["calibrated_sensor"]}
        key_frames: dict[str, Counter] = {s["token"]: Counter() for s in self.t["sample"]}
        chains: dict[tuple[str, str], list[dict]] = {}
        for sd in self.t["sample_data"]:
            sample = self.ref("sample_data", sd, "sample_token", "sample")
            pose = self.ref("sample_data", sd, "ego_pose_token", "ego_pose")
            cs = self.ref("sample_data", sd, "calibrated_sensor_token", "calibrated_sensor")
            if sample is None or pose is None or cs is None:
                continue
            channel = channel_of[cs["token"]]
            if sd.get("is_key_frame"):
                key_frames[sample["token"]][channel] += 1
            chains.setdefault((sample["scene_token"], channel), []).append(sd)
            self.check_file(sd, channel)
            size = stored_size(cs) if isinstance(cs.get("camera_model"), dict) else None
            if size is not None and (sd.get("width"), sd.get("height")) != size:
                self.problem("sample_data", sd["token"], "width/height", f"differ from the camera's image {size}")
        for (_, channel), rows in chains.items():
            self.chain("sample_data", sorted(rows, key=lambda r: r["timestamp"]), f"channel {channel} in a scene")
        for token, counts in key_frames.items():
            if counts.get("LIDAR_TOP", 0) != 1:
                self.problem("sample", token, "data", "needs exactly one key-frame LIDAR_TOP sample_data")
            for channel, count in counts.items():
                if count > 1:
                    self.problem("sample", token, "data", f"{count} key frames of {channel}")
        for pose in self.t["ego_pose"]:
            rotation = self.quaternion("ego_pose", pose)
            if rotation is not None and rotation.rotation_matrix[2, 2] < MIN_UP:
                self.problem("ego_pose", pose["token"], "rotation",
                             "ego z-axis is not up (ego frame FLU, docs/store-format.md §3.1)")

    def check_file(self, sd: dict, channel: str) -> None:
        path = self.store / sd.get("filename", "")
        if not path.is_file():
            self.problem("sample_data", sd["token"], "filename", f"{path} missing")
        elif channel == "LIDAR_TOP":
            if not path.name.endswith(".pcd.bin") or path.stat().st_size % 20:
                self.problem("sample_data", sd["token"], "filename",
                             f"{path}: not a 5-float .pcd.bin (docs/store-format.md §3.2)")
            elif not path.stat().st_size:
                self.problem("sample_data", sd["token"], "filename", f"{path}: empty scan (no points)")
            elif not np.all(np.isfinite(np.fromfile(path, dtype="<f4"))):
                self.problem("sample_data", sd["token"], "filename", f"{path}: scan holds non-finite values")
        elif sd.get("fileformat") in ("png", "jpg"):
            if image_size(path) != (sd.get("width"), sd.get("height")):
                self.problem("sample_data", sd["token"], "width/height", f"differ from {path}")
            elif not is_whole(path):
                self.problem("sample_data", sd["token"], "filename", f"{path}: truncated image (no end marker)")

    def check_annotations(self) -> None:
        per_instance: dict[str, list[dict]] = {}
        sample_time = {s["token"]: s["timestamp"] for s in self.t["sample"]}
        for a in self.t["sample_annotation"]:
            sample = self.ref("sample_annotation", a, "sample_token", "sample")
            if self.ref("sample_annotation", a, "instance_token", "instance") and sample:
                per_instance.setdefault(a["instance_token"], []).append(a)
            self.ref("sample_annotation", a, "visibility_token", "visibility")
            if len(a.get("attribute_tokens", [])) > 1:
                self.problem("sample_annotation", a["token"], "attribute_tokens", "more than one attribute")
            for attribute in a.get("attribute_tokens", []):
                if attribute not in self.index["attribute"]:
                    self.problem("sample_annotation", a["token"], "attribute_tokens", f"{attribute!r} unknown")
            size = np.asarray(a.get("size", []), dtype=np.float64)
            if size.shape != (3,) or not np.all(size > 0):
                self.problem("sample_annotation", a["token"], "size", "expected three positive numbers (w, l, h)")
            self.quaternion("sample_annotation", a)
        for instance in self.t["instance"]:
            self.ref("instance", instance, "category_token", "category")
            rows = sorted(per_instance.get(instance["token"], []), key=lambda r: sample_time[r["sample_token"]])
            if not rows:
                self.problem("instance", instance["token"], "first_annotation_token", "instance without annotations")
                continue
            self.chain("sample_annotation", rows, f"instance {instance['token']}")
            if len({self.index["sample"][r["sample_token"]]["scene_token"] for r in rows}) > 1:
                self.problem("instance", instance["token"], "token", "annotations in more than one scene")
            if (instance.get("first_annotation_token"), instance.get("last_annotation_token"),
                    instance.get("nbr_annotations")) != (rows[0]["token"], rows[-1]["token"], len(rows)):
                self.problem("instance", instance["token"], "first/last_annotation_token, nbr_annotations",
                             "do not match its annotations")

    def check_splits(self) -> None:
        path = self.folder / "splits.json"
        try:
            splits = read_store_json(path, "splits file")
        except ValueError as error:
            self.problems.append(str(error))
            return
        names = {s["name"] for s in self.t["scene"]}
        for split, scenes in splits.items() if isinstance(splits, dict) else []:
            if split in PREDEFINED_SPLITS:
                self.problems.append(f"{path}: field '{split}': a predefined nuScenes split name "
                                     "(docs/store-format.md §3.4)")
            if not isinstance(scenes, list) or not all(isinstance(s, str) and s in names for s in scenes):
                self.problems.append(f"{path}: field '{split}': not a list of scene names of scene.json")
                continue
            for scene, count in Counter(scenes).items():
                if count > 1:
                    self.problems.append(f"{path}: field '{split}': scene {scene!r} listed {count} times")
        if not isinstance(splits, dict):
            self.problems.append(f"{path}: expected {{split: [scene names]}}")

    def summary(self) -> str:
        categories = {c["token"]: c["name"] for c in self.t["category"]}
        classes = {i["token"]: categories.get(i["category_token"], "?") for i in self.t["instance"]}
        boxes = Counter(classes.get(a["instance_token"], "?") for a in self.t["sample_annotation"])
        cameras = sorted(s["channel"] for s in self.t["sensor"] if s["modality"] == "camera")
        return "\n".join([
            f"{self.folder}: {len(self.t['scene'])} scenes, {len(self.t['sample'])} samples, "
            f"{len(self.t['sample_data'])} sample_data, {len(self.t['sample_annotation'])} boxes",
            "  boxes per class: " + ", ".join(f"{k} {boxes[k]}" for k in sorted(boxes)),
            "  cameras: " + ", ".join(cameras)])


def check_store(store: Path, version: str | None = None) -> tuple[list[str], str]:
    """(problems, summary) of the store."""
    folder = version_folder(store, version)
    checker = Checker(store, folder, load_tables(folder))
    checker.run()
    return checker.problems, checker.summary()


def run(args) -> int:
    problems, text = check_store(args.store, args.version)
    print(text)
    for line in problems[:MAX_PROBLEMS_SHOWN]:
        print(line, file=sys.stderr)
    if len(problems) > MAX_PROBLEMS_SHOWN:
        print(f"... and {len(problems) - MAX_PROBLEMS_SHOWN} more problems", file=sys.stderr)
    print(f"{len(problems)} problem(s)" if problems else "store is valid")
    return 1 if problems else 0
