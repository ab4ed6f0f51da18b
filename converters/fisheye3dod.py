"""Fisheye3DOD -> nuScenes store rows, one (CARLA scene, vehicle, split) at a time (docs/store-format.md §6).

Frames: LIDAR_TOP = the dataset's LiDAR frame (x forward, y left, z up); ego = the LiDAR frame (the dataset evaluates
in it and defines no vehicle frame), so LIDAR_TOP's calibrated_sensor is the identity; global = CARLA's world in the
dataset's right-handed reading (location [x, -y, z], rotation [roll, -pitch, -yaw], its ``get_matrix``);
ego_pose = the LiDAR's ``sensor_metadata.txt`` pose. Cameras: OpenCV axes, T_lidar<-cam = sensor2lidar ·
SENSOR_FROM_CAMERA, all four sharing the root ``calib_results.txt`` (OCam). Boxes: ``bounding_box`` =
[x, y, z (gravity centre), l, w, h, yaw] in the LiDAR frame, stored in the global frame with the full pose rotation.
Images are linked, copied or, with ``--images crop WxH``, cut to the band around each fisheye's horizon
(:mod:`converters.image_crop`; the window comes from the scene's first posed frame).
"""
from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import numpy as np

import calibkit
from calibkit import datasets
from converters.background import BackgroundWriter
from converters.boxes import box_transforms, count_points_in_boxes
from converters.image_crop import crop_window, cropped_record, read_window
from converters.image_files import check_source_image
from converters.nuscenes_store import (attribute_rows, category_rows, chained_frame_tables, link_chain, log_and_map,
                                       pose_record, pose_records, token)
from converters.rotations import matrix_quaternions, yawed_quaternions
from converters.sensor_files import store_image, write_lidar
from converters.work import (BadInput, FrameBatch, Options, ScenePlan, read_scan_records, read_text, repeated,
                             run_cache, source_file)

DATASET = "fisheye3dod"
CLASSES = datasets.CLASSES[DATASET]
ATTRIBUTES = datasets.ATTRIBUTES[DATASET]   # vocabulary only: no box carries one
CAMERAS = {"CAM_FRONT": "fisheye_camera_front", "CAM_LEFT": "fisheye_camera_left",
           "CAM_RIGHT": "fisheye_camera_right", "CAM_BACK": "fisheye_camera_rear"}
LIDAR = "LIDAR_TOP"
SPLITS = {"train": "fisheye3dod_train", "val": "fisheye3dod_val"}
FRAME_PERIOD_US = 100_000      # CARLA frame -> time: 10 frames per second (2 Hz key frames, step 5) [inferred]
SENSOR_FROM_CAMERA = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0, 0, 0, 1.0]])
METADATA = re.compile(r"frame=(\d+),\s+.*?Transform\(Location\(x=([-.\d]+),\s+y=([-.\d]+),\s+z=([-.\d]+)\),\s+"
                      r"Rotation\(pitch=([-.\d]+),\s+yaw=([-.\d]+),\s+roll=([-.\d]+)\)\)")
NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
VISIBILITY_TOKEN = "4"         # not annotated [inferred]


def carla_matrix(location, rotation_deg) -> np.ndarray:
    """The dataset's ``get_matrix``: (x, y, z), (roll, pitch, yaw) in degrees -> 4x4 (docs/store-format.md §6.2)."""
    x, y, z = location
    roll, pitch, yaw = np.radians(rotation_deg)
    cy, sy, cr, sr, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    return np.array([[cp * cy, cy * sp * sr - sy * cr, -cy * sp * cr - sy * sr, x],
                     [sy * cp, sy * sp * sr + cy * cr, -sy * sp * cr + cy * sr, y],
                     [sp, -cp * sr, cp * cr, z], [0.0, 0.0, 0.0, 1.0]])


@run_cache(64)
def read_metadata(path: Path) -> dict[int, np.ndarray]:
    """``{frame: T_world<-sensor}`` of a ``sensor_metadata.txt``."""
    poses = {}
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        match = METADATA.search(line)
        if not match:
            raise BadInput(f"{path}:{number}: not 'frame=N, ... Transform(Location(...), Rotation(...))'")
        try:
            x, y, z, pitch, yaw, roll = (float(v) for v in match.groups()[1:])
        except ValueError:
            raise BadInput(f"{path}:{number}: malformed number") from None
        poses[int(match[1])] = carla_matrix((x, -y, z), (roll, -pitch, -yaw))
    return poses


def read_json_list(path: Path, items: str) -> list:
    """A JSON file holding a list; corrupt JSON or another type is BadInput naming the file."""
    try:
        document = json.loads(read_text(path))
    except ValueError as error:
        raise BadInput(f"{path}: corrupt JSON ({error})") from None
    if not isinstance(document, list):
        raise BadInput(f"{path}: expected a list of {items}")
    return document


def image_set_path(root: Path, split: str) -> Path:
    return root / "ImageSets-2hz" / f"{split}.json"


def frame_key(entry: dict) -> tuple[str, str, str]:
    return entry["scene_name"], entry["vehicle_name"], entry["frame_id"]


def read_image_set(root: Path, split: str) -> list[dict]:
    """The entries of a split list; BadInput naming the file and entry when a name is not plain or a frame is
    listed twice."""
    path = image_set_path(root, split)
    entries = read_json_list(path, "frame entries")
    for index, entry in enumerate(entries):
        for key in ("scene_name", "vehicle_name", "frame_id"):
            if not isinstance(entry, dict) or not NAME.match(str(entry.get(key, ""))) or \
                    str(entry.get(key)) in (".", ".."):
                raise BadInput(f"{path}: entry {index}: field '{key}': missing or not a plain name inside the root")
    twice = repeated(frame_key(entry) for entry in entries)
    if twice:
        raise BadInput(f"{path}: frame {'/'.join(twice[0])} listed {twice[1]} times (a duplicate entry)")
    return entries


def plan_scenes(root: Path, subsample: int, options: Options) -> list[ScenePlan]:
    """One scene per (CARLA scene, vehicle, split); training scenes keep every ``subsample``-th key frame. Planning
    reads only the split lists (dataset-level: ``skip_bad`` does not apply); a scene's bad metadata is found when
    it is converted."""
    load_camera(root)                       # dataset-level: a bad calib_results.txt stops even with skip_bad
    plans, split_of = [], {}
    for split, store_split in SPLITS.items():
        groups: dict[tuple[str, str], list[str]] = {}
        for entry in read_image_set(root, split):
            other = split_of.setdefault(frame_key(entry), split)
            if other != split:
                raise BadInput(f"{image_set_path(root, split)}: frame {'/'.join(frame_key(entry))} is also in "
                               f"{image_set_path(root, other)} (a frame in two splits)")
            groups.setdefault((entry["scene_name"], entry["vehicle_name"]), []).append(entry["frame_id"])
        for (scene, vehicle), frames in sorted(groups.items()):
            frames = sorted(frames, key=int)
            if split == "train":
                frames = frames[::subsample]
            plans.append(ScenePlan(f"fisheye3dod-{split}-{scene}-{vehicle}", store_split, f"{scene}/{vehicle}",
                                   tuple(frames)))
    return plans


@run_cache(2)
def load_camera(root: Path):
    return calibkit.load_camera(source_file(root / "calib_results.txt"))


def camera_record(camera, lidar_from_camera: np.ndarray, channel: str, scene: str, window=None) -> tuple[dict, dict]:
    """sensor and calibrated_sensor rows (docs/store-format.md §3.3: OCam K = [[f, 0, yc], [0, c f, xc], [0, 0, 1]],
    f = -ss[0]), with the ``--images crop`` ``window`` recorded when given."""
    sensor = {"token": token("sensor", DATASET, channel), "channel": channel, "modality": "camera"}
    f = -camera.ss[0]
    document = camera.to_dict()
    model = {"type": document["model"], **document}
    intrinsic = [[f, 0.0, camera.yc], [0.0, camera.c * f, camera.xc], [0.0, 0.0, 1.0]]
    if window is not None:
        model, intrinsic = cropped_record(model, intrinsic, window)
    calibrated = dict(token=token("calibrated_sensor", DATASET, scene, channel), sensor_token=sensor["token"],
                      camera_intrinsic=intrinsic, camera_model=model, **pose_record(lidar_from_camera))
    return sensor, calibrated


def read_labels(path: Path) -> tuple[list[dict], np.ndarray]:
    """The label objects of a frame and their ``bounding_box`` values (L, 7); BadInput naming the file and the
    first bad object when a box is not 7 finite JSON numbers with positive sizes, a class or id is missing or an id
    appears twice."""
    labels = read_json_list(path, "objects")
    boxes = [label.get("bounding_box", []) if isinstance(label, dict) else [] for label in labels]
    try:
        values = np.array(boxes, dtype=np.float64) if labels else np.zeros((0, 7))
    except (TypeError, ValueError, OverflowError):
        values = np.zeros(0)
    whole = values.shape == (len(labels), 7) and np.isfinite(values).all() and (values[:, 3:6] > 0).all() and \
        all(map(json_numbers, boxes))
    checked = []
    for index, label in enumerate(labels):
        if not whole:
            checked.append(label_box(path, index, boxes[index]))
        if label.get("class") not in CLASSES or not isinstance(label.get("id"), int):
            raise BadInput(f"{path}: object {index}: field 'class'/'id': expected one of {CLASSES} and an integer")
    twice = repeated(label["id"] for label in labels)
    if twice:
        raise BadInput(f"{path}: field 'id': object id {twice[0]} appears {twice[1]} times (a duplicate label)")
    return labels, values if whole else np.array(checked)


def json_numbers(values) -> bool:
    """Whether ``values`` is a list of JSON numbers (not strings, not booleans)."""
    return isinstance(values, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def label_box(path: Path, index: int, box) -> np.ndarray:
    """``box`` as 7 floats; BadInput naming ``path`` and object ``index`` unless 7 finite JSON numbers with positive
    sizes."""
    try:
        values = np.asarray(box, dtype=object).astype(np.float64) if json_numbers(box) else np.zeros(0)
    except (TypeError, ValueError, OverflowError):
        values = np.zeros(0)
    if values.shape != (7,) or not np.all(np.isfinite(values)):
        raise BadInput(f"{path}: object {index}: field 'bounding_box': expected 7 finite numbers")
    if not np.all(values[3:6] > 0):
        raise BadInput(f"{path}: object {index}: field 'bounding_box': non-positive box size")
    return values


def read_points(path: Path) -> np.ndarray:
    """LiDAR scan ``(N, 4)`` float32 (x, y, z, intensity; LiDAR frame)."""
    return read_scan_records(path, 4)


def frame_inputs(folder: Path, frame_id: str, lidar_poses: dict, camera_poses: dict, camera, windows: dict):
    """The scan ``(N, 4)``, labels, label boxes ``(L, 7)``, images (channel -> path) and ``--images crop`` pixels
    (channel -> array; none without ``windows``) of a frame; BadInput naming the file when one is missing or bad."""
    frame = int(frame_id)
    if frame not in lidar_poses:
        raise BadInput(f"{folder / 'lidar' / 'sensor_metadata.txt'}: no pose of frame {frame}")
    points = read_points(folder / "lidar" / f"{frame_id}.bin")
    labels, boxes = read_labels(folder / "label_3d" / f"{frame_id}.json")
    images, crops = {}, {}
    for channel, name in CAMERAS.items():
        images[channel] = check_source_image(folder / name / f"{frame_id}.png", camera.size)
        if frame not in camera_poses[channel]:
            raise BadInput(f"{folder / name / 'sensor_metadata.txt'}: no pose of frame {frame} "
                           "(an image without a pose)")
        if windows:
            crops[channel] = read_window(images[channel], camera.size, windows[channel])
    return points, labels, boxes, images, crops


def scene_poses(folder: Path) -> tuple[dict, dict]:
    """``({frame: T_world<-lidar}, {channel: {frame: T_world<-camera sensor}})`` of a scene folder."""
    return (read_metadata(folder / "lidar" / "sensor_metadata.txt"),
            {ch: read_metadata(folder / name / "sensor_metadata.txt") for ch, name in CAMERAS.items()})


@run_cache(8)
def crop_windows(root: Path, plan: ScenePlan, crop_size: tuple[int, int] | None) -> dict:
    """channel -> ``--images crop`` window from the scene's first frame posed for the LiDAR and that camera ({}
    without a crop)."""
    if not crop_size:
        return {}
    lidar_poses, camera_poses = scene_poses(root / plan.source)
    windows = {}
    for channel, poses in camera_poses.items():
        frame = next((int(f) for f in plan.frames if int(f) in lidar_poses and int(f) in poses), None)
        if frame is not None:
            windows[channel] = crop_window(load_camera(root), rig_at(lidar_poses, camera_poses, [channel], frame)[0],
                                           crop_size, f"{root / 'calib_results.txt'} ({channel})")
    return windows


def rig_at(lidar_poses: dict, camera_poses: dict, channels, frame: int) -> np.ndarray:
    """T_lidar<-camera (C, 4, 4) of ``channels`` at ``frame`` from the ``sensor_metadata.txt`` poses of the LiDAR
    and of each channel's camera (OpenCV camera axes)."""
    cameras = np.array([camera_poses[channel][frame] for channel in channels]).reshape(-1, 4, 4)
    return np.linalg.inv(lidar_poses[frame]) @ cameras @ SENSOR_FROM_CAMERA


def convert_frames(root: Path, out: Path, plan: ScenePlan, frames: tuple, options: Options) -> FrameBatch:
    """Write the sensor files of ``frames`` (a run of ``plan.frames``) under ``out``; records = ``(frame id,
    T_lidar<-camera (C, 4, 4) per channel, labels, boxes (L, 7), num_lidar_pts)`` of the converted frames."""
    folder = root / plan.source
    camera = load_camera(root)
    lidar_poses, camera_poses = scene_poses(folder)
    windows = crop_windows(root, plan, options.crop if options.images == "crop" else None)
    batch = FrameBatch()
    with BackgroundWriter() as background:
        read = functools.partial(frame_inputs, folder, lidar_poses=lidar_poses, camera_poses=camera_poses,
                                 camera=camera, windows=windows)
        for frame_id, (points, labels, boxes, images, crops) in batch.readable(plan, frames, read, options.skip_bad):
            for channel, source in images.items():
                background.submit(store_image, out / camera_filename(plan.source, channel, frame_id), options.images,
                                  source, crops.get(channel))
            background.submit(write_lidar, points, out / camera_filename(plan.source, LIDAR, frame_id))
            mounted = rig_at(lidar_poses, camera_poses, images, int(frame_id))
            batch.records.append((frame_id, mounted, [(label["id"], label["class"]) for label in labels], boxes,
                                  count_points_in_boxes(points[:, :3], box_transforms(boxes)).tolist()))
    return batch


def scene_tables(root: Path, plan: ScenePlan, records: list, options: Options) -> dict:
    """The scene's table rows (the fragment) from the records of its converted frames, in frame order; a camera
    that moves relative to the LiDAR between frames is BadInput."""
    folder = root / plan.source
    scene_name, vehicle = plan.source.split("/")
    camera = load_camera(root)
    lidar_poses, _ = scene_poses(folder)
    windows = crop_windows(root, plan, options.crop if options.images == "crop" else None)
    lidar_sensor = {"token": token("sensor", DATASET, LIDAR), "channel": LIDAR, "modality": "lidar"}
    lidar_cs = dict(token=token("calibrated_sensor", DATASET, plan.name, LIDAR), sensor_token=lidar_sensor["token"],
                    camera_intrinsic=[], **pose_record(np.eye(4)))
    log, map_record = log_and_map(plan.source, vehicle, scene_name.rsplit("-", 1)[-1][:10].replace("_", "-"),
                                  scene_name.split("-")[1] if scene_name.count("-") >= 3 else "carla")
    tables = {"sensor": [lidar_sensor], "calibrated_sensor": [lidar_cs], "log": [log], "map": [map_record],
              "category": category_rows(CLASSES), "attribute": attribute_rows(ATTRIBUTES)}
    rig = records[0][1] if records else np.zeros((0, 4, 4))     # T_lidar<-camera of the first converted frame
    frames, instances = [], {}
    world_from_lidar = np.array([lidar_poses[int(record[0])] for record in records]).reshape(-1, 4, 4)
    pose_rotations = matrix_quaternions(world_from_lidar[:, :3, :3])
    for (frame_id, mounted, labels, boxes, counts), pose, pose_rotation in zip(records, world_from_lidar,
                                                                            pose_rotations):
        moved = ~np.isclose(mounted[:, :3], rig[:, :3], atol=1e-4).all(axis=(1, 2))
        if moved.any():
            raise BadInput(f"{folder / list(CAMERAS.values())[np.argmax(moved)] / 'sensor_metadata.txt'}: frame "
                           f"{int(frame_id)}: the camera moved relative to the LiDAR (more than 0.1 mm / 1e-4 rad)")
        sample_token = token("sample", DATASET, plan.source, frame_id)
        centres = boxes[:, :3] @ pose[:3, :3].T + pose[:3, 3]
        rotations = yawed_quaternions(pose_rotation, boxes[:, 6])
        for (actor, name), box, centre, rotation, count in zip(labels, boxes.tolist(), centres.tolist(),
                                                               rotations.tolist(), counts):
            instances.setdefault(actor, []).append((name, {
                "token": token("sample_annotation", DATASET, plan.name, actor, frame_id),
                "sample_token": sample_token, "instance_token": token("instance", DATASET, plan.name, actor),
                "attribute_tokens": [], "visibility_token": VISIBILITY_TOKEN, "translation": centre,
                "size": [box[4], box[3], box[5]], "rotation": rotation, "num_lidar_pts": count,
                "num_radar_pts": 0}))
        frames.append(frame_id)
    for channel, mounted in zip(CAMERAS, rig):
        sensor, calibrated = camera_record(camera, mounted, channel, plan.name, windows.get(channel))
        tables["sensor"].append(sensor)
        tables["calibrated_sensor"].append(calibrated)
    scene_token = token("scene", DATASET, plan.name)
    tables.update(frame_tables(plan, scene_token, frames, lidar_poses, lidar_cs["token"],
                               {ch: row["token"] for ch, row in zip(CAMERAS, tables["calibrated_sensor"][1:])},
                               {ch: windows[ch][2:] if windows else camera.size for ch in CAMERAS}))
    tables.update(annotation_tables(folder, instances))
    if frames:
        tables["scene"] = [{"token": scene_token, "name": plan.name, "log_token": log["token"],
                            "nbr_samples": len(frames), "description": f"{plan.source} ({plan.split})",
                            "first_sample_token": tables["sample"][0]["token"],
                            "last_sample_token": tables["sample"][-1]["token"]}]
    return tables


def camera_filename(source: str, channel: str, frame_id: str) -> str:
    """Store path of a sensor reading (``.pcd.bin`` for LIDAR_TOP, ``.png`` for the cameras)."""
    scene_name, vehicle = source.split("/")
    suffix = "pcd.bin" if channel == LIDAR else "png"
    return f"samples/{channel}/{scene_name}__{vehicle}__{channel}__{frame_id}.{suffix}"


def frame_tables(plan: ScenePlan, scene_token: str, frames: list[str], lidar_poses: dict, lidar_cs_token: str,
                 camera_cs_tokens: dict, sizes: dict) -> dict:
    """sample, sample_data and ego_pose rows of the converted ``frames`` (every reading of a frame shares the
    LiDAR's pose and the frame's time)."""
    poses = pose_records(np.array([lidar_poses[int(f)] for f in frames]).reshape(-1, 4, 4))
    samples, ego_poses = [], []
    chains: dict[str, list] = {LIDAR: [], **{ch: [] for ch in camera_cs_tokens}}
    for frame_id, pose in zip(frames, poses):
        sample_token = token("sample", DATASET, plan.source, frame_id)
        stamp = int(frame_id) * FRAME_PERIOD_US
        samples.append({"token": sample_token, "timestamp": stamp, "scene_token": scene_token})
        readings = [(LIDAR, "pcd", 0, 0, lidar_cs_token)]
        readings += [(ch, "png", *sizes[ch], cs_token) for ch, cs_token in camera_cs_tokens.items()]
        for channel, fileformat, width, height, cs_token in readings:
            pose_token = token("ego_pose", DATASET, plan.source, frame_id, channel)
            ego_poses.append({"token": pose_token, "timestamp": stamp, **pose})
            chains[channel].append({
                "token": token("sample_data", DATASET, plan.source, frame_id, channel), "sample_token": sample_token,
                "ego_pose_token": pose_token, "calibrated_sensor_token": cs_token,
                "filename": camera_filename(plan.source, channel, frame_id), "fileformat": fileformat,
                "width": width, "height": height, "timestamp": stamp, "is_key_frame": True})
    return chained_frame_tables(samples, chains, ego_poses)


def annotation_tables(folder: Path, instances: dict) -> dict:
    """instance and sample_annotation rows: one instance per actor id, its (class, row) boxes chained in frame
    order; an actor whose class changes is BadInput."""
    instance_rows, annotations = [], []
    for actor, boxes in sorted(instances.items()):
        classes = {name for name, _ in boxes}
        if len(classes) > 1:
            raise BadInput(f"{folder / 'label_3d'}: object id {actor}: field 'class' changes between frames")
        rows = [row for _, row in boxes]
        link_chain(rows)
        annotations.extend(rows)
        instance_rows.append({"token": rows[0]["instance_token"], "category_token": token("category", *classes),
                              "nbr_annotations": len(rows), "first_annotation_token": rows[0]["token"],
                              "last_annotation_token": rows[-1]["token"]})
    return {"instance": instance_rows, "sample_annotation": annotations}
