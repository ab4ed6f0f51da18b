"""Readers of the KITTI-360 files a conversion needs (datasets.md §2.4-§2.7, §2.12), read-only.

Every reader raises :class:`BadInput` naming the file (and line or field) on malformed content.
Frames: poses are T_world<-pose (FRD IMU, 4x4); boxes are world-frame ``transform`` matrices [R diag(l, w, h) | T].
"""
from __future__ import annotations

import calendar
import re
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from converters.work import BadInput, read_scan_records, read_text

TIMESTAMP = re.compile(r"^(\d{4}-\d{2}-\d{2})[ _tT](\d{2}):(\d{2}):(\d{2})(?:\.(\d{1,9}))?$")
WINDOW = re.compile(r"^data_3d_semantics/train/(?P<seq>[A-Za-z0-9_]+)/static/(?P<start>\d+)_(?P<end>\d+)\.ply$")
# Timestamps are local clock strings without a zone; they are read as UTC so that the store does not depend on the
# converting machine's time zone (FishBEVOD uses the machine's zone, datasets.md §2.5) [inferred].
SCAN_FLOATS = 4


@dataclass(frozen=True)
class Window:
    split: str       # "train" | "val"
    sequence: str    # 2013_05_28_drive_XXXX_sync
    start: int
    end: int         # inclusive


@dataclass(frozen=True)
class XmlObject:
    kitti_id: int           # semanticId (= kittiId, datasets.md §2.12)
    instance_id: int
    timestamp: int          # frame, -1 for static objects
    transform: np.ndarray   # (4, 4) world <- unit cube


def read_timestamps(path: Path) -> list[int | None]:
    """Microseconds since the epoch per line (frame); None for an empty line (dropped frame)."""
    out: list[int | None] = []
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        line = line.strip()
        if not line:
            out.append(None)
            continue
        match = TIMESTAMP.match(line)
        if not match:
            raise BadInput(f"{path}:{number}: not a timestamp 'YYYY-MM-DD HH:MM:SS.nnnnnnnnn': {line[:40]!r}")
        date, hours, minutes, seconds, fraction = match.groups()
        year, month, day = (int(v) for v in date.split("-"))
        whole = calendar.timegm((year, month, day, int(hours), int(minutes), int(seconds), 0, 0, 0))
        out.append(whole * 1_000_000 + int((fraction or "0").ljust(9, "0")) // 1000)
    return out


def read_poses(path: Path) -> dict[int, np.ndarray]:
    """``{frame: T_world<-pose (4, 4)}`` from ``poses.txt`` (frame + 12 numbers per line)."""
    poses = {}
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise BadInput(f"{path}:{number}: not a number") from None
        if len(values) != 13 or not np.all(np.isfinite(values)) or values[0] != int(values[0]) or values[0] < 0:
            raise BadInput(f"{path}:{number}: expected a frame number and 12 finite numbers, got {len(values)} values")
        matrix = np.eye(4)
        matrix[:3] = np.reshape(values[1:], (3, 4))
        poses[int(values[0])] = matrix
    if not poses:
        raise BadInput(f"{path}: no poses")
    return poses


def read_windows(root: Path) -> list[Window]:
    """Annotation windows of the official train/val lists (``data_3d_semantics/train/2013_05_28_drive_*.txt``)."""
    windows = []
    for split in ("train", "val"):
        path = root / "data_3d_semantics" / "train" / f"2013_05_28_drive_{split}.txt"
        for number, line in enumerate(read_text(path).splitlines(), start=1):
            if not line.strip():
                continue
            match = WINDOW.match(line.strip())
            if not match or int(match["start"]) > int(match["end"]):
                raise BadInput(f"{path}:{number}: expected data_3d_semantics/train/<seq>/static/<start>_<end>.ply")
            windows.append(Window(split, match["seq"], int(match["start"]), int(match["end"])))
    return windows


def _matrix(element, path: Path, where: str) -> np.ndarray:
    try:
        rows, cols = int(element.findtext("rows")), int(element.findtext("cols"))
        values = np.array([float(v) for v in element.findtext("data").split()])
    except (TypeError, ValueError, AttributeError):
        raise BadInput(f"{path}: {where}: malformed opencv-matrix") from None
    if values.size != rows * cols or not np.all(np.isfinite(values)):
        raise BadInput(f"{path}: {where}: expected {rows}x{cols} finite numbers, got {values.size}")
    return values.reshape(rows, cols)


def read_bboxes(path: Path) -> list[XmlObject]:
    """Every ``<objectN>`` with a ``transform`` (others are skipped, as ``Annotation3D`` does), parsed one object at
    a time so that memory stays that of the objects, not of the whole document tree."""
    objects, depth = [], 0
    try:
        for event, element in ElementTree.iterparse(path, events=("start", "end")):
            depth += 1 if event == "start" else -1
            if event == "end" and depth == 1:
                objects.extend(_object(element, path))
                element.clear()
    except ElementTree.ParseError as error:
        raise BadInput(f"{path}: corrupt XML ({error})") from None
    except FileNotFoundError:
        raise BadInput(f"{path}: missing") from None
    except OSError as error:
        raise BadInput(f"{path}: unreadable ({error})") from None
    return objects


def _object(element, path: Path) -> list[XmlObject]:
    """The :class:`XmlObject` of an ``<objectN>`` element, none without a ``transform``."""
    transform = element.find("transform")
    if transform is None:
        return []
    where = element.tag
    try:
        kitti_id, instance_id, timestamp = (int(element.findtext(k)) for k in ("semanticId", "instanceId", "timestamp"))
    except (TypeError, ValueError):
        raise BadInput(f"{path}: {where}: semanticId, instanceId and timestamp must be integers") from None
    matrix = _matrix(transform, path, f"{where}.transform")
    if matrix.shape != (4, 4):
        raise BadInput(f"{path}: {where}.transform: expected 4x4, got {matrix.shape[0]}x{matrix.shape[1]}")
    return [XmlObject(kitti_id, instance_id, timestamp, matrix)]


def read_scan(path: Path) -> np.ndarray:
    """Velodyne scan ``(N, 4)`` float32 (x, y, z, reflectance; velodyne frame)."""
    return read_scan_records(path, SCAN_FLOATS)
