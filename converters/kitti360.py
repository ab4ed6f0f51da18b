"""KITTI-360 -> nuScenes store rows, one annotation window (scene) at a time (docs/store-format.md §3, §4).

Frames: global = the KITTI-360 world (z up); ego = FLU at the IMU, T_global<-ego = poses[f] · F with
F = diag(1, -1, -1, 1) (docs/store-format.md §4.3); LIDAR_TOP = the velodyne frame (FLU); cameras OpenCV (x right,
y down, z forward).
Samples: one per velodyne frame with a pose, timestamp and scan inside a window of the official train/val lists;
windows of a sequence are clipped so that they do not overlap (start = previous end + 1, as FishBEVOD).
Boxes: dynamic objects at the frame of their ``timestamp``; static objects in every frame whose scan has more than
``STATIC_MIN_POINTS`` points in the box within ``STATIC_RANGE_M`` of the velodyne (FishBEVOD's test without its
ground removal and voxel filter). ``num_lidar_pts`` = points of the raw scan inside the box.
Decisions (docs/store-format.md §4.6): scenes = annotation windows; channels CAM_LEFT (image_02) and CAM_RIGHT
(image_03); category names = the 10 detection classes (the ``kitti360`` evaluation preset maps them by identity); one
attribute per box, ``dynamic.static`` or ``dynamic.dynamic``; the scans of frames dropped by ``--subsample`` are
kept as LiDAR sweeps (``sweeps/LIDAR_TOP``, non-key-frame readings of the sample they precede); reflectance is stored unscaled; camera sample_data carry their own timestamps and the frame's pose
(KITTI-360 has one pose per frame); the perspective cameras and the SICK are not converted.
Images are linked, copied or, with ``--images crop WxH``, cut to the band around each fisheye's horizon
(:mod:`converters.image_crop`, recorded in ``camera_model["image_crop"]``).
"""
from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import calibkit
from calibkit import datasets
from calibkit.cli_support import UserError
from calibkit.io.kitti360_calib import read_transforms
from converters.background import BackgroundWriter
from converters.boxes import box_parameters, count_points_in_boxes
from converters.image_crop import crop_window, cropped_record, read_window
from converters.image_files import check_source_image
from converters.kitti360_source import (BadInput, XmlBoxes, bbox_parts, read_bboxes, read_poses, read_scan,
                                        read_timestamps, read_windows)
from converters.nuscenes_store import (attribute_rows, category_rows, chained_frame_tables, link_chain, log_and_map,
                                       pose_record, pose_records, token)
from converters.rotations import yawed_quaternions
from converters.sensor_files import store_image, write_lidar
from converters.work import RUN_CACHES, FrameBatch, Options, ScenePlan, repeated, run_cache, source_file

DATASET = "kitti360"
FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0, 1.0])
CLASSES = datasets.CLASSES[DATASET]
# kittiId (XML semanticId) -> (KITTI-360 label, detection class), docs/store-format.md §4.5. The one label table of
# the converter.
LABELS = {
    13: ("car", "car"), 36: ("unknown vehicle", "car"), 14: ("truck", "truck"), 15: ("trailer", "trailer"),
    16: ("caravan", "trailer"), 34: ("bus", "bus"), 33: ("train", "bus"), 18: ("bicycle", "bicycle"),
    17: ("motorcycle", "motorcycle"), 19: ("person", "pedestrian"), 20: ("rider", "pedestrian"), 21: ("pole", "pole"),
    22: ("smallpole", "pole"), 26: ("trash bin", "object"), 28: ("box", "object"), 27: ("vending machine", "object"),
    25: ("lamp", "object"), 6: ("gate", "object"), 37: ("unknown object", "object"),
    24: ("traffic sign", "traffic_sign"),
}
# Static boxes need more than this many scan points (FishBEVOD, docs/store-format.md §4.4); other labels: DEFAULT.
STATIC_MIN_POINTS = {"traffic sign": 1, "lamp": 1, "smallpole": 1, "trash bin": 2, "box": 2, "person": 2, "rider": 2,
                     "motorcycle": 2, "bicycle": 2}
STATIC_MIN_POINTS_DEFAULT = 3
STATIC_RANGE_M = 120.0
ATTRIBUTES = datasets.ATTRIBUTES[DATASET]  # FishBEVOD vocabulary
VISIBILITY_TOKEN = "4"   # KITTI-360 has no visibility annotation; FishBEVOD's constant [inferred]
SPLIT_NAMES = {"train": "kitti360_train", "val": "kitti360_val"}
LIDAR = "LIDAR_TOP"
# Sequences kept loaded: every sequence of a plan (KITTI-360 has 11), so the worker processes, forked after planning
# and prepare, inherit them instead of parsing each XML again.
SEQUENCES_KEPT = 16
# channel -> KITTI-360 camera: image_02 looks left, image_03 right (docs/store-format.md §4.3).
FISHEYES = {"CAM_LEFT": "image_02", "CAM_RIGHT": "image_03"}


@dataclass(frozen=True)
class Calibration:
    ego_from_velo: np.ndarray             # (4, 4) T_ego(FLU)<-velodyne
    ego_from_camera: dict                 # channel -> (4, 4)
    cameras: dict                         # channel -> calibkit camera


@run_cache(4)
def load_calibration(root: Path) -> Calibration:
    folder = root / "calibration"
    to_pose = read_transforms(source_file(folder / "calib_cam_to_pose.txt"))
    velo_from_cam0 = read_transforms(source_file(folder / "calib_cam_to_velo.txt"))[""]
    missing = [n for n in ("image_00", *FISHEYES.values()) if n not in to_pose]
    if missing:
        raise BadInput(f"{folder / 'calib_cam_to_pose.txt'}: field {missing[0]!r} missing")
    pose_from_velo = to_pose["image_00"] @ np.linalg.inv(velo_from_cam0)
    cameras = {ch: calibkit.load_camera(source_file(folder / f"{name}.yaml"), tangential=False)
               for ch, name in FISHEYES.items()}
    return Calibration(ego_from_velo=FLU_FROM_FRD @ pose_from_velo,
                       ego_from_camera={ch: FLU_FROM_FRD @ to_pose[name] for ch, name in FISHEYES.items()},
                       cameras=cameras)


@dataclass(frozen=True)
class SequenceFrames:
    poses: dict                 # frame -> T_world<-pose
    lidar_stamps: list          # µs per frame (None = dropped)
    camera_stamps: dict         # channel -> list


@dataclass(frozen=True)
class SequenceBoxes:
    objects: XmlBoxes           # the K objects of a known class, in file order
    translation: np.ndarray     # (K, 3) box centres (world)
    size: np.ndarray            # (K, 3) [w, l, h]
    rotation: np.ndarray        # (K, 4) [w, x, y, z], the yaw about +z
    min_points: np.ndarray      # (K,) a static box needs more scan points than this
    static: np.ndarray          # (S,) indices of the static objects
    dynamic: dict               # frame -> (D,) indices of the dynamic objects annotated at that frame


def sequence_boxes_from(objects: XmlBoxes, xml: Path) -> SequenceBoxes:
    """The boxes of a sequence's known-class ``objects`` with what does not depend on the frame computed once; a box
    of non-positive size or an object listed twice (same semanticId, instanceId and timestamp) is BadInput naming
    the object in ``xml``."""
    twice = repeated(zip(objects.kitti_id.tolist(), objects.instance_id.tolist(), objects.timestamp.tolist()))
    if twice:
        (kitti_id, instance_id, timestamp), count = twice
        raise BadInput(f"{xml}: object semanticId {kitti_id} instanceId {instance_id} timestamp {timestamp} appears "
                       f"{count} times (a duplicate object)")
    centres, sizes, yaws = box_parameters(objects.transform)
    bad = np.flatnonzero(~np.all(sizes > 0, axis=1))
    if len(bad):
        index, size = bad[0], np.round(sizes[bad[0]], 6).tolist()
        raise BadInput(f"{xml}: object semanticId {objects.kitti_id[index]} instanceId {objects.instance_id[index]} "
                       f"timestamp {objects.timestamp[index]}: field 'transform': non-positive box size {size}")
    order = np.argsort(objects.timestamp, kind="stable")
    frames, first = np.unique(objects.timestamp[order], return_index=True)
    groups = dict(zip(frames.tolist(), np.split(order, first[1:])))
    min_points = {kitti_id: STATIC_MIN_POINTS.get(label, STATIC_MIN_POINTS_DEFAULT)
                  for kitti_id, (label, _) in LABELS.items()}
    return SequenceBoxes(objects, centres, sizes[:, [1, 0, 2]], yawed_quaternions([1.0, 0.0, 0.0, 0.0], yaws),
                         np.array([min_points[k] for k in objects.kitti_id.tolist()], dtype=np.int64),
                         groups.pop(-1, np.zeros(0, dtype=np.int64)), groups)


def sequence_dir(root: Path, kind: str, sequence: str) -> Path:
    return root / kind / sequence


@run_cache(SEQUENCES_KEPT)
def load_sequence(root: Path, sequence: str) -> SequenceFrames:
    """Poses and timestamps of a sequence (what planning needs)."""
    velo = sequence_dir(root, "data_3d_raw", sequence) / "velodyne_points"
    lidar_stamps = read_timestamps(velo / "timestamps.txt")
    scans = sorted(p.name for p in (velo / "data").glob("*.bin")) if (velo / "data").is_dir() else []
    if scans and int(scans[-1][:-4]) >= len(lidar_stamps):
        raise BadInput(f"{velo / 'timestamps.txt'}: {len(lidar_stamps)} timestamps but scan {scans[-1]} exists "
                       "(mismatched timestamp count)")
    camera_stamps = {}
    for channel, name in FISHEYES.items():
        path = sequence_dir(root, "data_2d_raw", sequence) / name / "timestamps.txt"
        camera_stamps[channel] = read_timestamps(path)
        if len(camera_stamps[channel]) != len(lidar_stamps):
            raise BadInput(f"{path}: {len(camera_stamps[channel])} timestamps, the velodyne has {len(lidar_stamps)}"
                           " (mismatched timestamp count)")
    return SequenceFrames(read_poses(sequence_dir(root, "data_poses", sequence) / "poses.txt"), lidar_stamps,
                          camera_stamps)


def bbox_xml(root: Path, sequence: str) -> Path:
    return root / "data_3d_bboxes" / "train" / f"{sequence}.xml"


def read_objects(xml: Path, part: tuple[int, int] | None = None) -> XmlBoxes | str:
    """The objects of ``xml`` (of a byte range of its root's children with ``part``, :func:`bbox_parts`), or the
    BadInput message."""
    try:
        return read_bboxes(xml, part)
    except BadInput as error:
        return str(error)


def known_boxes(xml: Path, objects: XmlBoxes | str) -> SequenceBoxes | str:
    """The boxes of the known-class ``objects`` read from ``xml``, or the BadInput message."""
    if isinstance(objects, str):
        return objects
    try:
        return sequence_boxes_from(objects.subset(np.isin(objects.kitti_id, list(LABELS))), xml)
    except BadInput as error:
        return str(error)


def read_sequence_boxes(root: Path, sequence: str) -> SequenceBoxes | str:
    """The boxes of ``data_3d_bboxes/train/<sequence>.xml``, or the BadInput message of the file."""
    xml = bbox_xml(root, sequence)
    return known_boxes(xml, read_objects(xml))


class KeptBoxes(dict):
    """(root, sequence) -> what :func:`read_sequence_boxes` gave, for the last ``SEQUENCES_KEPT`` sequences."""

    def keep(self, key: tuple, boxes: SequenceBoxes | str) -> SequenceBoxes | str:
        self[key] = boxes
        while len(self) > SEQUENCES_KEPT:
            del self[next(iter(self))]
        return boxes

    cache_clear = dict.clear


KEPT_BOXES = KeptBoxes()
RUN_CACHES.append(KEPT_BOXES)


def sequence_boxes(root: Path, sequence: str) -> SequenceBoxes:
    """The boxes of a sequence, read once; BadInput naming the XML when it is bad, or when a dynamic object's
    ``timestamp`` names no frame of the sequence (it would be dropped without a word)."""
    boxes = KEPT_BOXES.get((root, sequence))
    if boxes is None:
        boxes = KEPT_BOXES.keep((root, sequence), read_sequence_boxes(root, sequence))
    if isinstance(boxes, str):
        raise BadInput(boxes)
    frames = len(load_sequence(root, sequence).lidar_stamps)
    stamps = boxes.objects.timestamp
    outside = np.flatnonzero((stamps < -1) | (stamps >= frames))
    if outside.size:
        k = int(outside[0])
        raise BadInput(f"{bbox_xml(root, sequence)}: object semanticId {int(boxes.objects.kitti_id[k])} instanceId "
                       f"{int(boxes.objects.instance_id[k])}: field 'timestamp' {int(stamps[k])} names no frame of "
                       f"the sequence (0..{frames - 1}, or -1 for a static object)")
    return boxes


def prepare(root: Path, plans: list[ScenePlan], options: Options, workers: int) -> None:
    """Read the boxes of the sequences that ``plans`` convert before their frames: with ``workers`` > 1 in that
    many processes, each XML cut into parts (:func:`bbox_parts`) when there are fewer sequences than workers, so
    that the forked conversion workers inherit them. A part that does not read has its whole XML read again here,
    which gives the file's own result or message. A bad XML stops here, or with ``--skip-bad`` gives its scenes
    that error when they are converted."""
    sequences = sorted({plan.source for plan in plans if not plan.error})
    if workers > 1 and sequences:
        pieces = -(-workers // len(sequences))
        tasks = [(sequence, part) for sequence in sequences for part in bbox_parts(bbox_xml(root, sequence), pieces)]
        if len(tasks) > 1:
            for sequence, boxes in _read_in_processes(root, tasks, workers).items():
                KEPT_BOXES.keep((root, sequence), boxes)
    for sequence in sequences:
        try:
            sequence_boxes(root, sequence)
        except BadInput:
            if not options.skip_bad:
                raise


def _read_in_processes(root: Path, tasks: list[tuple], workers: int) -> dict:
    """sequence -> its boxes or BadInput message, from ``tasks`` (sequence, part) read in up to ``workers``
    processes."""
    xmls = [bbox_xml(root, sequence) for sequence, _ in tasks]
    try:
        with ProcessPoolExecutor(min(workers, len(tasks))) as pool:
            objects = list(pool.map(read_objects, xmls, [part for _, part in tasks]))
    except BrokenProcessPool:
        raise UserError("a process reading the box XMLs died (killed, e.g. for lack of memory); nothing was "
                        "converted yet: run again with fewer --workers") from None
    parts: dict[str, list] = {}
    for (sequence, _), read in zip(tasks, objects):
        parts.setdefault(sequence, []).append(read)
    out = {}
    for sequence, read in parts.items():
        if len(read) > 1 and any(isinstance(r, str) for r in read):
            out[sequence] = read_sequence_boxes(root, sequence)
        else:
            out[sequence] = known_boxes(bbox_xml(root, sequence), read[0] if len(read) == 1 else XmlBoxes.joined(read))
    return out


def plan_scenes(root: Path, subsample: int, options: Options) -> list[ScenePlan]:
    """Scenes (one per clipped annotation window) with their frames; training scenes keep every ``subsample``-th
    frame starting with the first and the others as LiDAR sweeps (docs/store-format.md §4.6), validation scenes all. A sequence with bad poses or
    timestamps stops the planning, or with ``--skip-bad`` gives its scenes that error (bad boxes: :func:`prepare`)."""
    load_calibration(root)                  # dataset-level: bad calibration stops even with skip_bad
    windows = sorted(read_windows(root), key=lambda w: (w.sequence, w.start, w.end))
    plans, last_end = [], {}
    for window in windows:
        start = max(window.start, last_end.get(window.sequence, -1) + 1)
        last_end[window.sequence] = max(window.end, last_end.get(window.sequence, -1))
        if start > window.end:
            continue
        name = f"kitti360-{window.sequence.split('_')[-2]}-{start:010d}-{window.end:010d}"
        try:
            data = load_sequence(root, window.sequence)
        except BadInput as error:
            if not options.skip_bad:
                raise
            plans.append(ScenePlan(name, SPLIT_NAMES[window.split], window.sequence, (), str(error)))
            continue
        frames = [f for f in range(start, window.end + 1)
                  if f in data.poses and f < len(data.lidar_stamps) and data.lidar_stamps[f] is not None]
        if not frames:
            listing = root / "data_3d_semantics" / "train" / f"2013_05_28_drive_{window.split}.txt"
            error = (f"{listing}: window {window.sequence} {start}-{window.end} has no frame with a pose, a "
                     "timestamp and a scan")
            if not options.skip_bad:
                raise BadInput(error)
            plans.append(ScenePlan(name, SPLIT_NAMES[window.split], window.sequence, (), error))
            continue
        kept = frames[::subsample] if window.split == "train" else frames
        sweeps = tuple(sorted(set(frames) - set(kept)))
        plans.append(ScenePlan(name, SPLIT_NAMES[window.split], window.sequence, tuple(kept), sweeps=sweeps))
    return plans


@run_cache(4)
def crop_windows(root: Path, crop: tuple[int, int] | None) -> dict:
    """channel -> ``(x0, y0, w, h)`` of ``--images crop`` (:mod:`converters.image_crop`); {} without a crop."""
    if crop is None:
        return {}
    calibration = load_calibration(root)
    return {channel: crop_window(camera, calibration.ego_from_camera[channel], crop,
                                 f"{root / 'calibration' / (FISHEYES[channel] + '.yaml')} ({channel})")
            for channel, camera in calibration.cameras.items()}


def shared_tables(root: Path, windows: dict) -> dict:
    calibration = load_calibration(root)
    sensors = [{"token": token("sensor", DATASET, LIDAR), "channel": LIDAR, "modality": "lidar"}]
    calibrated = [dict(token=token("calibrated_sensor", DATASET, LIDAR), sensor_token=sensors[0]["token"],
                       camera_intrinsic=[], **pose_record(calibration.ego_from_velo))]
    for channel, camera in calibration.cameras.items():
        sensors.append({"token": token("sensor", DATASET, channel), "channel": channel, "modality": "camera"})
        intrinsic = [[camera.gamma1, 0.0, camera.u0], [0.0, camera.gamma2, camera.v0], [0.0, 0.0, 1.0]]
        model = camera_model(camera)
        if channel in windows:
            model, intrinsic = cropped_record(model, intrinsic, windows[channel])
        calibrated.append(dict(token=token("calibrated_sensor", DATASET, channel), sensor_token=sensors[-1]["token"],
                               camera_intrinsic=intrinsic, camera_model=model,
                               **pose_record(calibration.ego_from_camera[channel])))
    return {"sensor": sensors, "calibrated_sensor": calibrated, "category": category_rows(CLASSES),
            "attribute": attribute_rows(ATTRIBUTES)}


def camera_model(camera) -> dict:
    """The record of docs/store-format.md §3.3: calibkit's dictionary (``model``, ``width``, ``height``,
    ``parameters``) plus ``type`` = model."""
    document = camera.to_dict()
    return {"type": document["model"], **document}


def lidar_filename(sequence: str, frame: int, sweep: bool = False) -> str:
    return f"{'sweeps' if sweep else 'samples'}/{LIDAR}/{sequence}__{LIDAR}__{frame:010d}.pcd.bin"


def frame_boxes(data: SequenceBoxes, frame: int, scan: np.ndarray, world_from_velo: np.ndarray):
    """(object index, num_lidar_pts) of the boxes assigned to ``frame``, in the order of ``data.objects``."""
    transforms = data.objects.transform
    static = data.static[np.linalg.norm(transforms[data.static, :3, 3] - world_from_velo[:3, 3], axis=1)
                         <= STATIC_RANGE_M]
    dynamic = data.dynamic.get(frame, static[:0])
    selected = np.concatenate([dynamic, static])
    selected.sort()
    static = data.objects.timestamp[selected] == -1
    counts = count_points_in_boxes(scan[:, :3], np.linalg.inv(world_from_velo) @ transforms[selected])
    keep = ~static | (counts > data.min_points[selected])
    return zip(selected[keep].tolist(), counts[keep].tolist())


def frame_inputs(folders: dict, data: SequenceFrames, frame: int, cameras: dict, windows: dict, sweeps: dict):
    """The scan ``(N, 4)``, the images (channel -> path), their ``--images crop`` windows (channel -> pixels,
    empty without a crop) and the scans of its sweeps (sweep frame -> scan, ``sweeps[frame]``) of a posed frame;
    BadInput naming the file when one is missing or bad (a bad sweep makes its frame bad)."""
    scan = read_scan(folders[LIDAR] / f"{frame:010d}.bin")
    sweep_scans = {sweep: read_scan(folders[LIDAR] / f"{sweep:010d}.bin") for sweep in sweeps.get(frame, ())}
    images, crops = {}, {}
    for channel in FISHEYES:
        if data.camera_stamps[channel][frame] is None:
            raise BadInput(f"{folders[channel].parent / 'timestamps.txt'}:{frame + 1}: empty timestamp for an image "
                           "of a posed frame")
        images[channel] = check_source_image(folders[channel] / f"{frame:010d}.png", cameras[channel].size)
        if windows:
            crops[channel] = read_window(images[channel], cameras[channel].size, windows[channel])
    return scan, images, crops, sweep_scans


def scene_folders(root: Path, sequence: str) -> dict:
    """channel -> the source folder of its files (velodyne scans, fisheye images) in ``sequence``."""
    return {LIDAR: sequence_dir(root, "data_3d_raw", sequence) / "velodyne_points" / "data",
            **{ch: sequence_dir(root, "data_2d_raw", sequence) / name / "data_rgb" for ch, name in FISHEYES.items()}}


def convert_frames(root: Path, out: Path, plan: ScenePlan, frames: tuple, options: Options) -> FrameBatch:
    """Write the sensor files of ``frames`` (a run of ``plan.frames``) under ``out``; records = ``(frame,
    [(object index, num_lidar_pts), ...])`` of the converted frames."""
    data, boxes = load_sequence(root, plan.source), sequence_boxes(root, plan.source)
    calibration = load_calibration(root)
    windows = crop_windows(root, options.crop if options.images == "crop" else None)
    folders = scene_folders(root, plan.source)
    pose_from_velo = np.linalg.inv(FLU_FROM_FRD) @ calibration.ego_from_velo
    batch = FrameBatch()
    with BackgroundWriter() as background:
        read = functools.partial(frame_inputs, folders, data, cameras=calibration.cameras, windows=windows,
                                 sweeps=plan.sweeps_before())
        for frame, (scan, images, crops, sweep_scans) in batch.readable(plan, frames, read, options.skip_bad):
            for channel, source in images.items():
                background.submit(store_image, out / camera_filename(plan.source, channel, frame), options.images,
                                  source, crops.get(channel))
            background.submit(write_lidar, scan, out / lidar_filename(plan.source, frame))
            for sweep, sweep_scan in sweep_scans.items():
                background.submit(write_lidar, sweep_scan, out / lidar_filename(plan.source, sweep, sweep=True))
            batch.records.append((frame, list(frame_boxes(boxes, frame, scan, data.poses[frame] @ pose_from_velo))))
    return batch


def scene_tables(root: Path, plan: ScenePlan, records: list, options: Options) -> dict:
    """The scene's table rows (the fragment) from the records of its converted frames, in frame order."""
    data, boxes_data = load_sequence(root, plan.source), sequence_boxes(root, plan.source)
    calibration = load_calibration(root)
    windows = crop_windows(root, options.crop if options.images == "crop" else None)
    tables = shared_tables(root, windows)
    log, map_record = log_and_map(plan.source, "annieway", plan.source[:10], "karlsruhe")
    tables.update(log=[log], map=[map_record])
    sizes = {ch: windows[ch][2:] if windows else calibration.cameras[ch].size for ch in FISHEYES}
    frames, instances = [], {}
    kitti_ids, instance_ids = boxes_data.objects.kitti_id.tolist(), boxes_data.objects.instance_id.tolist()
    for frame, boxes in records:
        sample_token = token("sample", DATASET, plan.source, frame)
        for index, count in boxes:
            instances.setdefault((kitti_ids[index], instance_ids[index]), []).append((sample_token, index, count))
        frames.append(frame)
    scene_token = token("scene", DATASET, plan.name)
    tables.update(frame_tables(plan.source, scene_token, frames, data, sizes, plan.sweeps_before()))
    tables.update(annotation_tables(plan.name, instances, boxes_data))
    if frames:
        tables["scene"] = [{
            "token": scene_token, "name": plan.name, "log_token": log["token"], "nbr_samples": len(frames),
            "description": f"Sequence {plan.source} frames {plan.frames[0]}-{plan.frames[-1]}",
            "first_sample_token": tables["sample"][0]["token"], "last_sample_token": tables["sample"][-1]["token"]}]
    return tables


def camera_filename(sequence: str, channel: str, frame: int) -> str:
    return f"samples/{channel}/{sequence}__{channel}__{frame:010d}.png"


def frame_tables(sequence: str, scene_token: str, frames: list[int], data: SequenceFrames, sizes: dict,
                 sweeps: dict) -> dict:
    """sample, sample_data and ego_pose rows of the converted ``frames`` (one pose per frame, each sensor reading
    with its own timestamp), each frame's LiDAR chain preceded by its sweeps (``sweeps[frame]``: non-key-frame
    LIDAR_TOP readings of the sample they precede)."""
    samples, ego_poses = [], []
    chains: dict[str, list] = {channel: [] for channel in (LIDAR, *FISHEYES)}
    calibrated = {channel: token("calibrated_sensor", DATASET, channel) for channel in chains}

    def reading(frame: int, channel: str, sample_token: str, pose: dict, time_us: int, filename: str,
                fileformat: str, width: int, height: int, key: bool) -> None:
        pose_token = token("ego_pose", DATASET, sequence, frame, channel)
        ego_poses.append({"token": pose_token, "timestamp": time_us, **pose})
        chains[channel].append({
            "token": token("sample_data", DATASET, sequence, frame, channel), "sample_token": sample_token,
            "ego_pose_token": pose_token, "calibrated_sensor_token": calibrated[channel], "filename": filename,
            "fileformat": fileformat, "width": width, "height": height, "timestamp": time_us, "is_key_frame": key})

    posed = sorted({*frames, *(s for f in frames for s in sweeps.get(f, ()))})
    poses = dict(zip(posed, pose_records(np.array([data.poses[f] @ FLU_FROM_FRD for f in posed]).reshape(-1, 4, 4))))
    for frame in frames:
        sample_token = token("sample", DATASET, sequence, frame)
        samples.append({"token": sample_token, "timestamp": data.lidar_stamps[frame], "scene_token": scene_token})
        for sweep in sweeps.get(frame, ()):
            reading(sweep, LIDAR, sample_token, poses[sweep], data.lidar_stamps[sweep],
                    lidar_filename(sequence, sweep, sweep=True), "pcd", 0, 0, False)
        reading(frame, LIDAR, sample_token, poses[frame], data.lidar_stamps[frame], lidar_filename(sequence, frame),
                "pcd", 0, 0, True)
        for channel in FISHEYES:
            reading(frame, channel, sample_token, poses[frame], data.camera_stamps[channel][frame],
                    camera_filename(sequence, channel, frame), "png", *sizes[channel], True)
    return chained_frame_tables(samples, chains, ego_poses)


def annotation_tables(scene_name: str, instances: dict, data: SequenceBoxes) -> dict:
    """instance and sample_annotation rows: one instance per (kittiId, instanceId) of the scene, its boxes
    (sample token, object index, num_lidar_pts) in frame order, chained."""
    attributes = [token("attribute", name) for name in ATTRIBUTES[:2]]
    dynamic = (data.objects.timestamp >= 0).tolist()
    instance_rows, annotations = [], []
    for (kitti_id, instance_id), boxes in sorted(instances.items()):
        instance_token = token("instance", DATASET, scene_name, kitti_id, instance_id)
        indices = [index for _, index, _ in boxes]
        rows = []
        for (sample_token, index, count), translation, size, rotation in zip(
                boxes, data.translation[indices].tolist(), data.size[indices].tolist(),
                data.rotation[indices].tolist()):
            rows.append({"token": token("sample_annotation", DATASET, scene_name, kitti_id, instance_id,
                                        sample_token),
                         "sample_token": sample_token, "instance_token": instance_token,
                         "attribute_tokens": [attributes[dynamic[index]]],
                         "visibility_token": VISIBILITY_TOKEN, "translation": translation, "size": size,
                         "rotation": rotation, "num_lidar_pts": count, "num_radar_pts": 0})
        link_chain(rows)
        annotations.extend(rows)
        instance_rows.append({"token": instance_token, "category_token": token("category", LABELS[kitti_id][1]),
                              "nbr_annotations": len(rows), "first_annotation_token": rows[0]["token"],
                              "last_annotation_token": rows[-1]["token"]})
    return {"instance": instance_rows, "sample_annotation": annotations}
