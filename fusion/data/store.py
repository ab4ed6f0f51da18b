"""Index of a nuScenes-format store (docs/store-format.md §2): samples of a custom split and their sensor records.

Only the JSON tables are read (no devkit); they must pass :func:`calibkit.store_rules.table_problems` (fields,
links, the store path rule of ``filename``), else the first problem is the StoreError. Camera records carry ``camera_model`` (docs/store-format.md §3.3), in calibkit's
dictionary form ``{model, width, height, parameters}`` or the flat ``{type, width, height, <parameters>}``; a store
written with ``convertkit ... --images crop WxH`` adds ``"image_crop": {"source_size": [W, H], "window": [x0, y0, w,
h]}``: the image file is that window of the source image, the model's parameters stay those of the full source.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibkit import store_rules
from calibkit.store_rules import PREDEFINED_SPLITS, TABLES, table_problems
from fusion.data.poses import transform_matrix



class StoreError(ValueError):
    """The store is missing a file or field; the message names both."""


@dataclass(frozen=True)
class CameraRecord:
    channel: str
    filename: Path
    camera_model: dict
    cam_to_ego: np.ndarray
    width: int
    height: int
    source_size: tuple[int, int] | None = None
    window: tuple[int, int, int, int] | None = None


@dataclass(frozen=True)
class FrameRecord:
    """One sample: LiDAR file and transforms, cameras, global annotations with their global velocities."""

    token: str
    lidar_file: Path
    lidar_to_ego: np.ndarray
    ego_to_global: np.ndarray
    cameras: tuple[CameraRecord, ...]
    annotations: tuple[dict, ...]
    categories: tuple[str, ...]
    velocities: np.ndarray


def table_folder(root: Path) -> Path:
    """The version folder holding the tables (``root`` itself or its only sub-folder with ``sample.json``)."""
    try:
        return store_rules.table_folder(root)
    except ValueError as error:
        raise StoreError(str(error)) from None


class StoreIndex:
    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise StoreError(f"{self.root}: store directory not found")
        self.folder = table_folder(self.root)
        self.dataroot = self.folder.parent
        tables = {name: self._table(name) for name in TABLES}
        problems = table_problems(self.folder, tables)
        if problems:
            raise StoreError(problems[0])
        self.samples = {s["token"]: s for s in tables["sample"]}
        self.sample_seconds = {token: 1e-6 * s["timestamp"] for token, s in self.samples.items()}
        self.scenes = {s["token"]: s for s in tables["scene"]}
        self.poses = {p["token"]: p for p in tables["ego_pose"]}
        self.calibrated = {c["token"]: c for c in tables["calibrated_sensor"]}
        self.sensors = {s["token"]: s for s in tables["sensor"]}
        categories = {c["token"]: c["name"] for c in tables["category"]}
        self.instance_category = {i["token"]: categories[i["category_token"]] for i in tables["instance"]}
        self.annotations = {a["token"]: a for a in tables["sample_annotation"]}
        self.key_frames: dict[str, dict[str, dict]] = {}
        for record in tables["sample_data"]:
            if record.get("is_key_frame"):
                sensor = self.sensors[self.calibrated[record["calibrated_sensor_token"]]["sensor_token"]]
                self.key_frames.setdefault(record["sample_token"], {})[sensor["channel"]] = record
        self.sample_annotations: dict[str, list[dict]] = {}
        for annotation in tables["sample_annotation"]:
            self.sample_annotations.setdefault(annotation["sample_token"], []).append(annotation)

    def _table(self, name: str) -> list[dict]:
        try:
            return store_rules.read_store_json(self.folder / f"{name}.json", "table")
        except ValueError as error:
            raise StoreError(str(error)) from None

    def split(self, name: str) -> list[str]:
        """Sample tokens of a custom split (``splits.json``), scene by scene in chain order."""
        path = self.folder / "splits.json"
        if name in PREDEFINED_SPLITS:
            raise StoreError(f"{path}: split {name!r} is a predefined nuScenes name; use a custom one (docs/store-format.md §3.4)")
        try:
            splits = store_rules.read_store_json(path, "splits file")
        except ValueError as error:
            raise StoreError(str(error)) from None
        if not isinstance(splits, dict) or not isinstance(splits.get(name), list):
            raise StoreError(f"{path}: field {name!r}: missing or not a list of scene names")
        by_name = {scene["name"]: scene for scene in self.scenes.values()}
        tokens = []
        for k, scene_name in enumerate(splits[name]):
            if not isinstance(scene_name, str) or scene_name not in by_name:
                raise StoreError(f"{path}: field {name!r}: unknown scene {scene_name!r}")
            if scene_name in splits[name][:k]:
                raise StoreError(f"{path}: field {name!r}: scene {scene_name!r} listed "
                                 f"{splits[name].count(scene_name)} times")
            token = by_name[scene_name]["first_sample_token"]
            while token:
                tokens.append(token)
                token = self.samples[token]["next"]
        return tokens

    def frame(self, token: str) -> FrameRecord:
        records = self.key_frames.get(token, {})
        if "LIDAR_TOP" not in records:
            raise StoreError(f"{self.folder}: sample {token!r} has no key-frame LIDAR_TOP sample_data")
        lidar = records["LIDAR_TOP"]
        cameras = []
        for channel in sorted(records):
            record = records[channel]
            calibration = self.calibrated[record["calibrated_sensor_token"]]
            if self.sensors[calibration["sensor_token"]]["modality"] != "camera":
                continue
            if "camera_model" not in calibration:
                raise StoreError(f"{self.folder / 'calibrated_sensor.json'}: record {calibration['token']!r}: "
                                 "field 'camera_model' missing")
            model = dict(calibration["camera_model"])
            where = f"{self.folder / 'calibrated_sensor.json'}: record {calibration['token']!r}"
            source_size, window = image_crop(model.pop("image_crop", None), where)
            cameras.append(CameraRecord(channel, self.dataroot / record["filename"], model,
                                        transform_matrix(calibration["translation"], calibration["rotation"]),
                                        int(record["width"]), int(record["height"]), source_size, window))
        lidar_calibration = self.calibrated[lidar["calibrated_sensor_token"]]
        pose = self.poses[lidar["ego_pose_token"]]
        annotations = tuple(self.sample_annotations.get(token, []))
        return FrameRecord(token, self.dataroot / lidar["filename"],
                           transform_matrix(lidar_calibration["translation"], lidar_calibration["rotation"]),
                           transform_matrix(pose["translation"], pose["rotation"]), tuple(cameras), annotations,
                           tuple(self.instance_category[a["instance_token"]] for a in annotations),
                           np.array([self.velocity(a) for a in annotations]).reshape(-1, 2))

    def velocity(self, annotation: dict) -> list[float]:
        """Global xy velocity from the neighbouring annotations of the instance (the devkit's ``box_velocity``)."""
        return list(store_rules.box_velocity(annotation, self.annotations, self.sample_seconds)[:2])


def image_crop(record: dict | None, where: str):
    """``(source_size, window)`` of a ``camera_model["image_crop"]`` record (``(None, None)`` without one)."""
    if record is None:
        return None, None
    try:
        source = tuple(int(v) for v in record["source_size"])
        window = tuple(int(v) for v in record["window"])
    except (KeyError, TypeError, ValueError):
        raise StoreError(f"{where}: field 'camera_model.image_crop' needs 'source_size' [W, H] and 'window' "
                         "[x0, y0, w, h]") from None
    x0, y0, w, h = window if len(window) == 4 else (-1,) * 4
    if len(source) != 2 or min(x0, y0) < 0 or w <= 0 or h <= 0 or x0 + w > source[0] or y0 + h > source[1]:
        raise StoreError(f"{where}: field 'camera_model.image_crop': window {list(window)} does not fit the source "
                         f"size {list(source)}")
    return source, window


def calibkit_camera(camera_model: dict, where: str):
    """A calibkit camera from a ``camera_model`` record in either accepted form (:mod:`calibkit.store_camera`)."""
    import calibkit
    from calibkit.store_camera import store_camera

    try:
        return store_camera(camera_model)[0]
    except calibkit.CalibrationError as error:
        raise StoreError(f"{where}: field 'camera_model': {error}") from None
