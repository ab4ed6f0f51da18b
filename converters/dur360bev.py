"""Dur360BEV -> nuScenes store rows, one contiguous run of train or test frames (scene) at a time
(docs/store-format.md §5).

Frames: LIDAR_TOP = the Ouster frame (x forward, y left, z up); ego = the LiDAR frame (labels are given in it; no
vehicle frame or lever arm is published), so LIDAR_TOP's calibrated_sensor is the identity; global = a local
east-north-up plane about ``ENU_ORIGIN`` (equirectangular projection of the OXTS latitude/longitude, z = altitude),
ego rotation R_z(yaw) R_y(pitch) R_x(roll) [inferred: KITTI OXTS convention, yaw 0 = east, counter-clockwise].
Cameras: the dual-fisheye frame is split into two upright hemisphere images (undoing the stored ±90° rotations),
co-located with and axis-aligned to the LiDAR as the official models assume, each with the ideal 203° equidistant
OCam model ``calibkit.OCam.equidistant(H, H, 203)``, unless ``--calibration`` gives the file ``calibkit
fill-dur360bev`` writes (an OCam model and T_lidar<-camera per hemisphere) or one camera file for both lenses.
The hemisphere images are derived files, so they are always written (``--images link`` cannot apply);
``--images crop WxH`` writes the W x H window around each hemisphere's horizon (:mod:`converters.image_crop`).
Labels: ``Type dz dy dx x y z yaw`` (box centre, LiDAR frame); there are no track ids, so every box is its own
instance (no velocities, as the dataset's NDS without velocity protocol).
"""
from __future__ import annotations

import datetime
import functools
import json
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

import calibkit
from calibkit import datasets
from calibkit.dur360bev_fill import FORMAT as FILL_FORMAT
from calibkit.dur360bev_rig import CHANNEL_OF_HALF, LENS_FOV_DEG, nominal_camera_from_lidar, upright_halves
from calibkit.cli_support import UserError
from converters.background import BackgroundWriter
from converters.boxes import box_transforms, count_points_in_boxes
from converters.image_crop import crop_window, cropped_record, cut_window
from converters.image_files import is_whole
from converters.kitti360_source import read_timestamps
from converters.nuscenes_store import (attribute_rows, category_rows, chained_frame_tables, log_and_map, pose_record,
                                       pose_records, token)
from converters.rotations import matrix_quaternions, yawed_quaternions
from converters.sensor_files import LIDAR_RECORD, store_image, write_lidar
from converters.work import (BadInput, FrameBatch, Options, ScenePlan, read_json, read_scan_records, read_text,
                             repeated, run_cache, source_file)

DATASET = "dur360bev"
CLASSES = datasets.CLASSES[DATASET]
# label Type -> class; the official BEV targets merge Bus and Truck into Car; other types are ignored as there.
LABELS = {"Car": "car", "Bus": "car", "Truck": "car", "Pedestrian": "pedestrian", "Cyclist": "cyclist"}
MODALITIES = ("image", "labels", "ouster_points", "oxts")
OUSTER_FIELDS = 9           # x y z intensity t reflectivity ring ambient range(mm)
OUSTER_RECORD = np.dtype([("xyzi", "V16"), ("t", "<f4"), ("reflectivity", "<f4"), ("ring", "<f4"),
                          ("ambient", "<f4"), ("range", "<f4")])
ENU_ORIGIN = (54.75635, -1.54795)   # centre of the dataset's OSM box (lat, lon in degrees)
EARTH_RADIUS = 6378137.0
SPLITS = {"train_indices": "dur360bev_train", "test_indices": "dur360bev_test"}
LIDAR = "LIDAR_TOP"
VISIBILITY_TOKEN = "4"   # not annotated [inferred]


def frame_stems(root: Path) -> list[str]:
    """Sorted stems of ``image/data/*.png`` (the official loader's index order)."""
    folder = root / "image" / "data"
    if not folder.is_dir():
        raise BadInput(f"{folder}: missing")
    return sorted(p.stem for p in folder.glob("*.png") if len(p.name) == 14)


def read_split(root: Path, count: int) -> dict[str, list[int]]:
    """``metadata/dataset_indices.json`` = {"train_indices": [...], "test_indices": [...]} (the shipped pickle is
    never unpickled); an index listed twice or in both lists is BadInput naming it."""
    path = root / "metadata" / "dataset_indices.json"
    if not path.is_file() and (root / "metadata" / "dataset_indices.pkl").is_file():
        raise BadInput(f"{path}: missing; the converter does not unpickle metadata/dataset_indices.pkl: write its "
                       "two index lists as JSON {\"train_indices\": [...], \"test_indices\": [...]}")
    try:
        document = json.loads(read_text(path))
    except ValueError as error:
        raise BadInput(f"{path}: corrupt JSON ({error})") from None
    for key in SPLITS:
        values = document.get(key) if isinstance(document, dict) else None
        if not isinstance(values, list) or not all(isinstance(v, int) and 0 <= v < count for v in values):
            raise BadInput(f"{path}: field '{key}': expected a list of frame indices below {count}")
        twice = repeated(values)
        if twice:
            raise BadInput(f"{path}: field '{key}': index {twice[0]} listed {twice[1]} times (a duplicate index)")
    both = sorted(set(document["train_indices"]) & set(document["test_indices"]))
    if both:
        raise BadInput(f"{path}: field 'test_indices': index {both[0]} is also in 'train_indices' (a frame in two "
                       "splits)")
    return {key: document[key] for key in SPLITS}


@run_cache(2)
def load_index(root: Path) -> tuple[list[str], dict[str, list]]:
    """Frame stems and the timestamps of every modality (equal counts asserted, as the official loader)."""
    stems = frame_stems(root)
    stamps = {m: read_timestamps(root / m / "timestamps.txt") for m in MODALITIES}
    for modality, values in stamps.items():
        if len(values) != len(stems):
            raise BadInput(f"{root / modality / 'timestamps.txt'}: {len(values)} timestamps for {len(stems)} frames "
                           "(mismatched timestamp count)")
    return stems, stamps


def plan_scenes(root: Path, subsample: int, options: Options) -> list[ScenePlan]:
    """Scenes = maximal runs of consecutive indices of one split; training runs keep every ``subsample``-th frame.
    Everything planning reads is dataset-level (one index, one split file), so ``--skip-bad`` does not apply. The
    hemisphere camera models are built here, once, for the size of the first frame (workers inherit them)."""
    stems, _ = load_index(root)
    plans = []
    for key, split in SPLITS.items():
        indices = sorted(read_split(root, len(stems))[key])
        runs: list[list[int]] = []
        for index in indices:
            if runs and index == runs[-1][-1] + 1:
                runs[-1].append(index)
            else:
                runs.append([index])
        for run in runs:
            frames = run[::subsample] if key == "train_indices" else run
            name = f"dur360bev-{split.split('_')[1]}-{stems[run[0]]}-{stems[run[-1]]}"
            plans.append(ScenePlan(name, split, "", tuple(stems[i] for i in frames)))
    first = cv2.imread(str(root / "image" / "data" / f"{stems[0]}.png"), cv2.IMREAD_UNCHANGED) if stems else None
    if first is not None:                   # an unreadable frame is reported when it is converted
        for channel in CHANNEL_OF_HALF.values():
            hemisphere_rig(options.calibration, channel, first.shape[0])
    return plans


@run_cache(8)
def hemisphere_rig(calibration: Path | None, channel: str, size: int):
    """``(camera, T_lidar<-camera (4, 4), source)`` of a hemisphere: from ``calibkit fill-dur360bev``'s JSON (its
    OCam model and extrinsics per channel), from a single camera file (both lenses, official mounting), or the
    official ideal 203° lens co-located with the LiDAR."""
    pose = np.linalg.inv(nominal_camera_from_lidar(channel))
    if calibration is None:
        return (calibkit.OCam.equidistant(size, size, LENS_FOV_DEG), pose,
                f"ideal equidistant {LENS_FOV_DEG:g} deg (calibkit.OCam.equidistant), as the official code")
    document = None
    if calibration.suffix.lower() == ".json":          # the user's file, not the source's: no source path rule
        document = read_json(calibration, "calibration")
    if isinstance(document, dict) and document.get("format") == FILL_FORMAT:
        try:
            record = document.get("cameras", {}).get(channel)
            camera = calibkit.camera_from_dict({k: v for k, v in record["camera_model"].items() if k != "type"},
                                               f"{calibration}: cameras.{channel}.camera_model")
            pose = np.array(record["lidar_from_camera"]["matrix"], dtype=float).reshape(4, 4)
        except (TypeError, KeyError, ValueError, AttributeError):   # a field missing or of another type
            raise UserError(f"{calibration}: cameras.{channel}: needs camera_model and lidar_from_camera.matrix "
                            "(a 4x4 list)") from None
        if not np.all(np.isfinite(pose)) or not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6):
            raise UserError(f"{calibration}: cameras.{channel}.lidar_from_camera: not a rigid transform")
        source = f"{calibration.name}: {record.get('intrinsics_source')}; {record.get('extrinsics_source')}"
    else:
        camera, source = calibkit.load_camera(calibration), calibration.name
    if (camera.width, camera.height) != (size, size):
        raise UserError(f"{calibration}: calibration is for {camera.width}x{camera.height} images, the hemispheres "
                        f"are {size}x{size}")
    return camera, pose, source


def hemispheres(path: Path) -> dict[str, np.ndarray]:
    """Upright hemisphere images of a stored dual-fisheye frame (BGR): the loader's ``pre_dualfisheye``."""
    image = cv2.imread(str(source_file(path)), cv2.IMREAD_COLOR)
    if image is None or not is_whole(path):
        raise BadInput(f"{path}: missing, unreadable or truncated image")
    height, width = image.shape[:2]
    if width != 2 * height:
        raise BadInput(f"{path}: expected a dual-fisheye frame of width 2 x height, got {width}x{height}")
    return upright_halves(image)


def read_points(path: Path) -> np.ndarray:
    """Ouster cloud -> (N, 5) x, y, z, intensity, ring of the points with a return (range > 0)."""
    cloud = read_scan_records(path, OUSTER_FIELDS).view(OUSTER_RECORD).reshape(-1)
    kept = cloud[cloud["range"] > 0]
    points = np.empty(len(kept), dtype=LIDAR_RECORD)
    points["xyzi"], points["ring"] = kept["xyzi"], kept["ring"]
    return points.view("<f4").reshape(-1, 5)


def read_labels(path: Path) -> list[tuple[str, np.ndarray]]:
    """(class, [x, y, z, l, w, h, yaw]) per label line of a known type."""
    out = []
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            dz, dy, dx, x, y, z, yaw = (float(v) for v in fields[1:])
        except ValueError:
            raise BadInput(f"{path}:{number}: expected 'Type dz dy dx x y z yaw'") from None
        if not np.all(np.isfinite([dz, dy, dx, x, y, z, yaw])):
            raise BadInput(f"{path}:{number}: non-finite value")
        if min(dz, dy, dx) <= 0:
            raise BadInput(f"{path}:{number}: non-positive box size")
        if fields[0] in LABELS:
            out.append((LABELS[fields[0]], np.array([x, y, z, dx, dy, dz, yaw])))
    return out


def read_oxts(path: Path) -> np.ndarray:
    """T_global<-lidar (4, 4) from ``lat lon alt roll pitch yaw``."""
    lines = read_text(path).splitlines()
    try:
        lat, lon, alt, roll, pitch, yaw = (float(v) for v in lines[0].split())
    except (ValueError, IndexError):
        raise BadInput(f"{path}:1: expected 6 numbers 'lat lon alt roll pitch yaw'") from None
    lat0, lon0 = ENU_ORIGIN
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    pose[:3, 3] = [EARTH_RADIUS * np.cos(np.radians(lat0)) * np.radians(lon - lon0),
                   EARTH_RADIUS * np.radians(lat - lat0), alt]
    return pose


def camera_record(camera, source: str, channel: str, pose: np.ndarray, window) -> dict:
    """calibrated_sensor row of a hemisphere (docs/store-format.md §3.3: OCam K, f = -ss[0]), with its
    ``--images crop`` window if any."""
    f = -camera.ss[0]
    document = camera.to_dict()
    document["source"] = source
    model = {"type": document["model"], **document}
    intrinsic = [[f, 0.0, camera.yc], [0.0, camera.c * f, camera.xc], [0.0, 0.0, 1.0]]
    if window is not None:
        model, intrinsic = cropped_record(model, intrinsic, window)
    return dict(token=token("calibrated_sensor", DATASET, channel), sensor_token=token("sensor", DATASET, channel),
                camera_intrinsic=intrinsic, camera_model=model, **pose_record(pose))


def frame_inputs(root: Path, stem: str, stamps: dict, position: dict):
    """The points ``(N, 5)``, labels, T_global<-lidar and upright hemisphere images of the frame ``stem`` (at
    ``position[stem]`` in the index); BadInput naming the file when one is missing or bad."""
    index = position[stem]
    points = read_points(root / "ouster_points" / "data" / f"{stem}.bin")
    labels = read_labels(root / "labels" / "data" / f"{stem}.txt")
    world_from_lidar = read_oxts(root / "oxts" / "data" / f"{stem}.txt")
    images = hemispheres(root / "image" / "data" / f"{stem}.png")
    for modality in MODALITIES:
        if stamps[modality][index] is None:
            raise BadInput(f"{root / modality / 'timestamps.txt'}:{index + 1}: empty timestamp")
    return points, labels, world_from_lidar, images


@run_cache(8)
def hemisphere_window(calibration: Path | None, channel: str, size: int, crop: tuple[int, int] | None):
    """The ``--images crop`` window of a ``size`` x ``size`` hemisphere (None: the whole hemisphere)."""
    if crop is None:
        return None
    camera, pose, _ = hemisphere_rig(calibration, channel, size)
    return crop_window(camera, pose, crop, f"{calibration or 'ideal model'} ({channel})")


def convert_frames(root: Path, out: Path, plan: ScenePlan, frames: tuple, options: Options) -> FrameBatch:
    """Write the sensor files of ``frames`` (a run of ``plan.frames``) under ``out``; records = ``(stem, channel
    -> hemisphere size, T_global<-lidar, classes, boxes (L, 7), num_lidar_pts)`` of the converted frames."""
    stems, stamps = load_index(root)
    position = {stem: i for i, stem in enumerate(stems)}
    crop = options.crop if options.images == "crop" else None
    batch = FrameBatch()
    with BackgroundWriter() as background:
        read = functools.partial(frame_inputs, root, stamps=stamps, position=position)
        for stem, (points, labels, world_from_lidar, images) in batch.readable(plan, frames, read, options.skip_bad):
            background.submit(write_lidar, points, out / filename(LIDAR, stem))
            sizes = {}
            for channel, image in images.items():
                sizes[channel] = image.shape[0]
                window = hemisphere_window(options.calibration, channel, image.shape[0], crop)
                pixels = image if window is None else cut_window(image, (image.shape[0],) * 2, window,
                                                                 f"{root / 'image' / 'data' / stem}.png")
                background.submit(store_image, out / filename(channel, stem), options.images, None, pixels)
            boxes = np.array([box for _, box in labels]).reshape(-1, 7)
            batch.records.append((stem, sizes, world_from_lidar, [name for name, _ in labels], boxes,
                                  count_points_in_boxes(points[:, :3], box_transforms(boxes)).tolist()))
    return batch


def scene_tables(root: Path, plan: ScenePlan, records: list, options: Options) -> dict:
    """The scene's table rows (the fragment) from the records of its converted frames, in frame order; frames whose
    hemispheres differ in size from the first converted frame's are BadInput."""
    stems, stamps = load_index(root)
    first_day = datetime.datetime.fromtimestamp(stamps["ouster_points"][0] // 1_000_000, datetime.timezone.utc)
    log, map_record = log_and_map("dur360bev", "dur360bev", f"{first_day:%Y-%m-%d}", "durham")
    lidar_sensor = {"token": token("sensor", DATASET, LIDAR), "channel": LIDAR, "modality": "lidar"}
    tables = {"log": [log], "map": [map_record], "category": category_rows(CLASSES), "attribute": attribute_rows(()),
              "sensor": [lidar_sensor],
              "calibrated_sensor": [dict(token=token("calibrated_sensor", DATASET, LIDAR),
                                         sensor_token=lidar_sensor["token"], camera_intrinsic=[],
                                         **pose_record(np.eye(4)))]}
    crop = options.crop if options.images == "crop" else None
    first = records[0][1] if records else {}
    for stem, sizes, *_ in records:
        if sizes != first:
            raise BadInput(f"{root / 'image' / 'data' / stem}.png: hemispheres of {sizes} px, the scene's first frame "
                           f"has {first} px")
    for channel, size in first.items():
        camera, pose, source = hemisphere_rig(options.calibration, channel, size)
        tables["sensor"].append({"token": token("sensor", DATASET, channel), "channel": channel, "modality": "camera"})
        tables["calibrated_sensor"].append(camera_record(camera, source, channel, pose,
                                                         hemisphere_window(options.calibration, channel, size, crop)))
    frames = [(stem, {ch: crop or (size, size) for ch, size in sizes.items()}) for stem, sizes, *_ in records]
    poses = [world_from_lidar for _, _, world_from_lidar, *_ in records]
    scene_token = token("scene", DATASET, plan.name)
    tables.update(frame_tables(scene_token, frames, poses, stamps, {stem: i for i, stem in enumerate(stems)}))
    tables.update(annotation_tables([(stem, *boxes) for stem, _, _, *boxes in records], poses))
    if frames:
        tables["scene"] = [{"token": scene_token, "name": plan.name, "log_token": log["token"],
                            "nbr_samples": len(frames), "description": f"Dur360BEV frames {plan.frames[0]}-"
                            f"{plan.frames[-1]} ({plan.split})", "first_sample_token": tables["sample"][0]["token"],
                            "last_sample_token": tables["sample"][-1]["token"]}]
    return tables


def filename(channel: str, stem: str) -> str:
    """Store path of a sensor reading (``.pcd.bin`` for LIDAR_TOP, ``.png`` for the hemispheres)."""
    return f"samples/{channel}/dur360bev__{channel}__{stem}.{'pcd.bin' if channel == LIDAR else 'png'}"


def frame_tables(scene_token: str, frames: list[tuple], poses: list, stamps: dict, position: dict) -> dict:
    """sample, sample_data and ego_pose rows of the converted ``frames`` ((stem, channel -> image size)), at
    ``poses`` T_global<-lidar: the LiDAR's pose for every reading, the camera readings at the image timestamps."""
    records = pose_records(np.array(poses).reshape(-1, 4, 4))
    samples, ego_poses = [], []
    chains: dict[str, list] = {LIDAR: [], **{ch: [] for ch in CHANNEL_OF_HALF.values()}}
    for (stem, sizes), pose in zip(frames, records):
        sample_token = token("sample", DATASET, stem)
        index = position[stem]
        stamp = stamps["ouster_points"][index]
        samples.append({"token": sample_token, "timestamp": stamp, "scene_token": scene_token})
        readings = [(LIDAR, "pcd", 0, 0, stamp)]
        readings += [(ch, "png", *size, stamps["image"][index]) for ch, size in sizes.items()]
        for channel, fileformat, width, height, time_us in readings:
            pose_token = token("ego_pose", DATASET, stem, channel)
            ego_poses.append({"token": pose_token, "timestamp": time_us, **pose})
            chains[channel].append({
                "token": token("sample_data", DATASET, stem, channel), "sample_token": sample_token,
                "ego_pose_token": pose_token, "calibrated_sensor_token": token("calibrated_sensor", DATASET, channel),
                "filename": filename(channel, stem), "fileformat": fileformat, "width": width, "height": height,
                "timestamp": time_us, "is_key_frame": True})
    return chained_frame_tables(samples, chains, ego_poses)


def annotation_tables(frames: list, poses: list) -> dict:
    """instance and sample_annotation rows: every box of a frame (stem, classes, boxes (L, 7) [x, y, z, l, w, h,
    yaw] in the LiDAR frame, num_lidar_pts) is its own instance, stored in the global frame of the frame's pose."""
    instances, annotations = [], []
    pose_rotations = matrix_quaternions(np.array(poses).reshape(-1, 4, 4)[:, :3, :3])
    for (stem, classes, boxes, counts), world_from_lidar, pose_rotation in zip(frames, poses, pose_rotations):
        sample_token = token("sample", DATASET, stem)
        centres = boxes[:, :3] @ world_from_lidar[:3, :3].T + world_from_lidar[:3, 3]
        rotations = yawed_quaternions(pose_rotation, boxes[:, 6])
        for number, (name, box, centre, rotation, count) in enumerate(zip(classes, boxes.tolist(), centres.tolist(),
                                                                          rotations.tolist(), counts)):
            instance_token = token("instance", DATASET, stem, number)
            annotation_token = token("sample_annotation", DATASET, stem, number)
            annotations.append({
                "token": annotation_token, "sample_token": sample_token, "instance_token": instance_token,
                "attribute_tokens": [], "visibility_token": VISIBILITY_TOKEN, "translation": centre,
                "size": [box[4], box[3], box[5]], "rotation": rotation, "num_lidar_pts": count, "num_radar_pts": 0,
                "prev": "", "next": ""})
            instances.append({"token": instance_token, "category_token": token("category", name),
                              "nbr_annotations": 1, "first_annotation_token": annotation_token,
                              "last_annotation_token": annotation_token})
    return {"instance": instances, "sample_annotation": annotations}
