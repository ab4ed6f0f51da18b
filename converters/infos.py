"""``convertkit infos STORE --format mmdet3d|mmdet3d-v0 [--sweeps N] [--version NAME] [--out DIR]``: MMDetection3D
info files of a store (docs/ecosystem.md).

``mmdet3d`` writes ``<out>/<version>_infos_<split>.pkl`` per split of ``splits.json`` in MMDetection3D 1.x's layout
(``{"metainfo": {"categories", "dataset", "version", "info_version"}, "data_list": [...]}``). Paths are basenames,
to be joined with the dataset's ``data_prefix`` (``pts='samples/LIDAR_TOP'``, ``sweeps='sweeps/LIDAR_TOP'``, one
``samples/<CHANNEL>`` per camera). Per sample: ``lidar_points`` with ``lidar2ego``, ``ego2global``, up to N
``lidar_sweeps`` (the previous scans of the LiDAR chain, with ``lidar2sensor`` = sweep LiDAR <- key LiDAR),
every camera's ``img_path``, ``cam2img`` (the 3x3 ``camera_intrinsic``), ``cam2ego``, ``lidar2cam``, the full
``camera_model`` and, for pinhole cameras only, ``lidar2img``; ``instances`` with ``bbox_3d`` = [x, y, z (gravity
centre), l, w, h, yaw] in the LiDAR frame (``NuScenesDataset`` builds ``LiDARInstance3DBoxes(...,
origin=(0.5, 0.5, 0.5))``), ``bbox_label``/``bbox_label_3d``, the LiDAR-frame ``velocity`` (devkit rule: prev/next
annotations, NaN beyond 1.5 s), ``num_lidar_pts`` and ``num_radar_pts`` (0: no radar); ``cam_instances`` per camera
through its true model (:mod:`converters.camera_instances`).

``mmdet3d-v0`` writes the same content in the older ``{"infos": [...], "metadata": {"version"}}`` layout (``cams``,
``sweeps`` with ``sensor2lidar_rotation``/``_translation``, ``gt_boxes``, ``gt_names``, ``gt_velocity``,
``valid_flag``), with paths joined to the store path as given on the command line, as MMDetection3D's converter
writes them.

Only a store that ``convertkit check`` calls valid is read (its first problem is the one-line error otherwise). Only
the project's own output is pickled; nothing is unpickled.
"""
from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np
from pyquaternion import Quaternion

from calibkit.cli_support import UserError, atomic_write_bytes
from calibkit.store_camera import store_camera
from calibkit.store_rules import box_velocity, read_store_json
from converters.camera_instances import camera_instance
from converters.check import Checker, load_tables, version_folder

FORMATS = ("mmdet3d", "mmdet3d-v0")
DEFAULT_SWEEPS = 10


def register(subparsers) -> None:
    parser = subparsers.add_parser("infos", help="write MMDetection3D info files of a nuScenes store",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path, help="store root (dataroot)")
    parser.add_argument("--format", required=True, choices=FORMATS, help="info layout: MMDetection3D 1.x or 0.x")
    parser.add_argument("--sweeps", type=int, default=DEFAULT_SWEEPS, help="previous LiDAR scans per sample")
    parser.add_argument("--version", help="version folder (default: the only one)")
    parser.add_argument("--out", type=Path, help="output folder (default: the store root)")
    parser.set_defaults(func=run)


def matrix(record: dict) -> np.ndarray:
    """4x4 of a record's translation and rotation [w, x, y, z]."""
    out = np.eye(4)
    out[:3, :3] = Quaternion(record["rotation"]).rotation_matrix
    out[:3, 3] = record["translation"]
    return out


@dataclass
class Reading:
    """One sample_data in the frames the infos need: ``sensor2ego`` and ``ego2global`` 4x4, ``sensor2lidar`` 4x4
    (this sensor -> the sample's key-frame LiDAR)."""

    record: dict
    calibrated: dict
    sensor2ego: np.ndarray
    ego2global: np.ndarray
    sensor2lidar: np.ndarray


@dataclass
class SampleBoxes:
    """A sample's annotated boxes in its key-frame LiDAR frame: ``boxes`` ``(N, 7)`` [x, y, z, l, w, h, yaw] with the
    gravity centre, ``velocity`` ``(N, 2)``, class ``names``, ``annotations`` (store rows)."""

    boxes: np.ndarray
    velocity: np.ndarray
    names: list[str]
    annotations: list[dict]


@dataclass
class SampleFrames:
    sample: dict
    lidar: Reading
    sweeps: list[Reading]
    cameras: dict[str, Reading]
    boxes: SampleBoxes


class StoreIndex:
    """The tables of a checked store, indexed for the info writers."""

    def __init__(self, t: dict):
        self.t = t
        self.channel_of = {s["token"]: s["channel"] for s in t["sensor"]}
        self.calibrated = {c["token"]: c for c in t["calibrated_sensor"]}
        self.poses = {p["token"]: p for p in t["ego_pose"]}
        self.sample_data = {sd["token"]: sd for sd in t["sample_data"]}
        categories = {c["token"]: c["name"] for c in t["category"]}
        self.instance_class = {i["token"]: categories[i["category_token"]] for i in t["instance"]}
        self.annotations = {a["token"]: a for a in t["sample_annotation"]}
        self.sample_seconds = {s["token"]: 1e-6 * s["timestamp"] for s in t["sample"]}
        self.by_sample: dict[str, list] = {}
        for a in t["sample_annotation"]:
            self.by_sample.setdefault(a["sample_token"], []).append(a)
        self.key_frames: dict[str, dict[str, dict]] = {}
        for sd in t["sample_data"]:
            if sd["is_key_frame"]:
                self.key_frames.setdefault(sd["sample_token"], {})[self.channel(sd)] = sd

    def channel(self, sd: dict) -> str:
        return self.channel_of[self.calibrated[sd["calibrated_sensor_token"]]["sensor_token"]]

    def reading(self, sd: dict, global2lidar: np.ndarray) -> Reading:
        calibrated = self.calibrated[sd["calibrated_sensor_token"]]
        sensor2ego, ego2global = matrix(calibrated), matrix(self.poses[sd["ego_pose_token"]])
        return Reading(sd, calibrated, sensor2ego, ego2global, global2lidar @ ego2global @ sensor2ego)

    def samples(self, scene_names: set[str], sweeps: int):
        """``SampleFrames`` of the samples of these scenes, in table order."""
        scenes = {s["token"] for s in self.t["scene"] if s["name"] in scene_names}
        for sample in self.t["sample"]:
            if sample["scene_token"] in scenes:
                yield self.frames(sample, sweeps)

    def frames(self, sample: dict, sweeps: int) -> SampleFrames:
        """One sample's readings in its key-frame LiDAR frame, with up to ``sweeps`` previous LiDAR scans."""
        readings = self.key_frames[sample["token"]]
        lidar_record = readings["LIDAR_TOP"]
        lidar2ego = matrix(self.calibrated[lidar_record["calibrated_sensor_token"]])
        ego2global = matrix(self.poses[lidar_record["ego_pose_token"]])
        global2lidar = np.linalg.inv(ego2global @ lidar2ego)
        lidar = self.reading(lidar_record, global2lidar)
        previous, sd = [], lidar_record
        while len(previous) < sweeps and sd["prev"]:
            sd = self.sample_data[sd["prev"]]
            previous.append(self.reading(sd, global2lidar))
        cameras = {channel: self.reading(sd, global2lidar) for channel, sd in sorted(readings.items())
                   if "camera_model" in self.calibrated[sd["calibrated_sensor_token"]]}
        return SampleFrames(sample, lidar, previous, cameras, self.boxes(sample, global2lidar))

    def boxes(self, sample: dict, global2lidar: np.ndarray) -> SampleBoxes:
        rows, speeds, names = [], [], []
        annotations = self.by_sample.get(sample["token"], [])
        for a in annotations:
            centre = global2lidar[:3, :3] @ a["translation"] + global2lidar[:3, 3]
            rotation = Quaternion(matrix=global2lidar[:3, :3]) * Quaternion(a["rotation"])
            width, length, height = a["size"]
            rows.append([*centre, length, width, height, rotation.yaw_pitch_roll[0]])
            speeds.append((global2lidar[:3, :3] @ box_velocity(a, self.annotations, self.sample_seconds))[:2])
            names.append(self.instance_class[a["instance_token"]])
        return SampleBoxes(np.array(rows, dtype=np.float64).reshape(-1, 7),
                           np.array(speeds, dtype=np.float64).reshape(-1, 2), names, annotations)


def camera_instances(reading: Reading, boxes: SampleBoxes, labels: list[int]) -> list[dict]:
    camera, offset = store_camera(reading.calibrated["camera_model"], reading.record["filename"])
    cam_from_lidar = np.linalg.inv(reading.sensor2lidar)
    size = (reading.record["width"], reading.record["height"])
    seen = (camera_instance(camera, offset, size, cam_from_lidar, box, speed, label)
            for box, speed, label in zip(boxes.boxes, boxes.velocity, labels))
    return [instance for instance in seen if instance is not None]


def v1_info(index: int, frames: SampleFrames, classes: list[str]) -> dict:
    """One ``data_list`` entry of the MMDetection3D 1.x layout."""
    labels = [classes.index(name) for name in frames.boxes.names]
    lidar = frames.lidar
    images, cam_instances = {}, {}
    for channel, reading in frames.cameras.items():
        lidar2cam = np.linalg.inv(reading.sensor2lidar)
        image = {"img_path": PurePosixPath(reading.record["filename"]).name, "height": reading.record["height"],
                 "width": reading.record["width"], "cam2img": reading.calibrated["camera_intrinsic"],
                 "camera_model": reading.calibrated["camera_model"], "cam2ego": reading.sensor2ego.tolist(),
                 "lidar2cam": lidar2cam.tolist(), "sample_data_token": reading.record["token"],
                 "timestamp": reading.record["timestamp"] * 1e-6}
        if reading.calibrated["camera_model"].get("model", reading.calibrated["camera_model"].get("type")) \
                == "pinhole":
            view = np.eye(4)
            view[:3, :3] = reading.calibrated["camera_intrinsic"]
            image["lidar2img"] = (view @ lidar2cam).tolist()
        images[channel] = image
        cam_instances[channel] = camera_instances(reading, frames.boxes, labels)
    sweeps = [{"timestamp": s.record["timestamp"] * 1e-6, "ego2global": s.ego2global.tolist(),
               "sample_data_token": s.record["token"],
               "lidar_points": {"lidar_path": s.record["filename"], "lidar2ego": s.sensor2ego.tolist(),
                                "lidar2sensor": np.linalg.inv(s.sensor2lidar).tolist()}} for s in frames.sweeps]
    instances = [{"bbox_3d": box.tolist(), "bbox_label": label, "bbox_label_3d": label,
                  "bbox_3d_isvalid": a["num_lidar_pts"] > 0, "velocity": speed.tolist(),
                  "num_lidar_pts": a["num_lidar_pts"], "num_radar_pts": 0, "instance_token": a["instance_token"],
                  "sample_annotation_token": a["token"]}
                 for box, speed, label, a in zip(frames.boxes.boxes, frames.boxes.velocity, labels,
                                                 frames.boxes.annotations)]
    return {"sample_idx": index, "token": frames.sample["token"], "timestamp": frames.sample["timestamp"] * 1e-6,
            "ego2global": lidar.ego2global.tolist(),
            "lidar_points": {"num_pts_feats": 5, "lidar_path": PurePosixPath(lidar.record["filename"]).name,
                             "lidar2ego": lidar.sensor2ego.tolist()},
            "lidar_sweeps": sweeps, "images": images, "instances": instances, "cam_instances": cam_instances}


def v0_sensor(reading: Reading, data_root: str) -> dict:
    """A ``cams`` or ``sweeps`` entry of the 0.x layout."""
    sensor2ego_rotation = Quaternion(matrix=reading.sensor2ego[:3, :3], atol=1e-6)
    ego2global_rotation = Quaternion(matrix=reading.ego2global[:3, :3], atol=1e-6)
    entry = {"data_path": f"{data_root}/{reading.record['filename']}", "type": "lidar",
             "sample_data_token": reading.record["token"],
             "sensor2ego_translation": reading.sensor2ego[:3, 3].tolist(),
             "sensor2ego_rotation": sensor2ego_rotation.elements.tolist(),
             "ego2global_translation": reading.ego2global[:3, 3].tolist(),
             "ego2global_rotation": ego2global_rotation.elements.tolist(),
             "timestamp": reading.record["timestamp"],
             "sensor2lidar_rotation": reading.sensor2lidar[:3, :3], "sensor2lidar_translation": reading.sensor2lidar[:3, 3]}
    if "camera_model" in reading.calibrated:
        entry.update(type="camera", cam_intrinsic=np.array(reading.calibrated["camera_intrinsic"]),
                     camera_model=reading.calibrated["camera_model"])
    return entry


def v0_info(frames: SampleFrames, data_root: str) -> dict:
    """One ``infos`` entry of the MMDetection3D 0.x layout (the boxes as in the 1.x layout)."""
    lidar, boxes = frames.lidar, frames.boxes
    lidar_entry = v0_sensor(lidar, data_root)
    return {"lidar_path": lidar_entry["data_path"], "token": frames.sample["token"], "num_features": 5,
            "sweeps": [v0_sensor(s, data_root) for s in frames.sweeps],
            "cams": {channel: v0_sensor(r, data_root) for channel, r in frames.cameras.items()},
            "lidar2ego_translation": lidar_entry["sensor2ego_translation"],
            "lidar2ego_rotation": lidar_entry["sensor2ego_rotation"],
            "ego2global_translation": lidar_entry["ego2global_translation"],
            "ego2global_rotation": lidar_entry["ego2global_rotation"], "timestamp": frames.sample["timestamp"],
            "gt_boxes": boxes.boxes, "gt_names": np.array(boxes.names, dtype=object), "gt_velocity": boxes.velocity,
            "num_lidar_pts": np.array([a["num_lidar_pts"] for a in boxes.annotations], dtype=np.int64),
            "num_radar_pts": np.zeros(len(boxes.annotations), dtype=np.int64),
            "valid_flag": np.array([a["num_lidar_pts"] > 0 for a in boxes.annotations], dtype=bool)}


def dataset_name(folder: Path) -> str:
    """``kitti360`` of ``v1.0-kitti360``."""
    return folder.name.split("-", 1)[1] if "-" in folder.name else folder.name


def checked_tables(store: Path, version: str | None) -> tuple[Path, dict]:
    """The version folder and tables of a store that ``convertkit check`` calls valid (UserError with its first
    problem otherwise)."""
    folder = version_folder(store, version)
    t = load_tables(folder)
    checker = Checker(store, folder, t)
    checker.run()
    if checker.problems:
        raise UserError(f"{checker.problems[0]} ({len(checker.problems)} problem(s); see convertkit check)")
    return folder, t


def write_infos(store: Path, layout: str, sweeps: int, version: str | None, out: Path | None) \
        -> dict[str, tuple[Path, int]]:
    """Write the info files of every split of a checked store: ``{split: (path, samples)}``."""
    if layout not in FORMATS:
        raise UserError(f"--format: expected one of {', '.join(FORMATS)}, got {layout!r}")
    if sweeps < 0:
        raise UserError(f"--sweeps: expected a count >= 0, got {sweeps}")
    folder, t = checked_tables(store, version)
    splits = read_store_json(folder / "splits.json", "splits file")     # checked_tables has read it
    classes = [c["name"] for c in t["category"]]
    index = StoreIndex(t)
    written = {}
    for split, names in sorted(splits.items()):
        samples = index.samples(set(names), sweeps)
        if layout == "mmdet3d":
            document = {"metainfo": {"categories": {name: k for k, name in enumerate(classes)},
                                     "dataset": dataset_name(folder), "version": folder.name, "split": split,
                                     "info_version": "1.1"},
                        "data_list": [v1_info(k, frames, classes) for k, frames in enumerate(samples)]}
            count = len(document["data_list"])
        else:
            document = {"infos": [v0_info(frames, str(store)) for frames in samples],
                        "metadata": {"version": folder.name}}
            count = len(document["infos"])
        path = (out or store) / f"{folder.name}_infos_{split}.pkl"
        atomic_write_bytes(path, pickle.dumps(document, protocol=4))
        written[split] = (path, count)
    return written


def run(args) -> int:
    for path, count in write_infos(args.store, args.format, args.sweeps, args.version, args.out).values():
        print(f"{path}: {count} samples")
    return 0
