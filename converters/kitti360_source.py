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
class XmlBoxes:
    """The objects of a bbox XML that have a ``transform``, in file order (K of them)."""
    kitti_id: np.ndarray      # (K,) int64 semanticId (= kittiId, datasets.md §2.12)
    instance_id: np.ndarray   # (K,) int64
    timestamp: np.ndarray     # (K,) int64 frame, -1 for static objects
    transform: np.ndarray     # (K, 4, 4) float64 world <- unit cube

    def __len__(self) -> int:
        return len(self.kitti_id)

    def subset(self, keep: np.ndarray) -> XmlBoxes:
        """The objects selected by ``keep`` (a (K,) mask or indices), in file order."""
        return XmlBoxes(self.kitti_id[keep], self.instance_id[keep], self.timestamp[keep], self.transform[keep])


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


def read_bboxes(path: Path) -> XmlBoxes:
    """Every child of the root with a ``transform`` (others are skipped, as ``Annotation3D`` does). Only end events
    are read and each object is cleared once taken, so memory stays that of the fields kept, not of the document
    tree; the numbers are converted all at once."""
    objects = _ObjectTexts(path)
    try:
        transform = None
        for _, element in ElementTree.iterparse(path):
            if element.tag == "transform":
                transform = element
            elif transform is not None and element.find("transform") is transform:
                objects.add(element, transform)
                element.clear()
                transform = None
    except ElementTree.ParseError as error:
        raise BadInput(f"{path}: corrupt XML ({error})") from None
    except FileNotFoundError:
        raise BadInput(f"{path}: missing") from None
    except OSError as error:
        raise BadInput(f"{path}: unreadable ({error})") from None
    return objects.boxes()


def _numbers(texts: list[str]) -> bool:
    """Whether every text is a number."""
    try:
        np.array(texts, dtype=np.float64)
    except ValueError:
        return False
    return True


class _ObjectTexts:
    """The checked fields of each object :class:`XmlBoxes` keeps; its 16 transform numbers still as texts, one run
    per object in ``numbers``, until all are read."""

    INTEGERS = ("semanticId", "instanceId", "timestamp")

    def __init__(self, path: Path):
        self.path = path
        self.tags, self.integers, self.numbers = [], [], []

    def add(self, element, transform) -> None:
        """Keep an object: BadInput naming it when an id is not an integer or its transform not a 4x4 matrix."""
        tag = element.tag
        try:
            self.integers.append([int(element.findtext(name)) for name in self.INTEGERS])
        except (TypeError, ValueError):
            raise BadInput(f"{self.path}: {tag}: semanticId, instanceId and timestamp must be integers") from None
        rows, cols = ((transform.findtext(name) or "").strip() for name in ("rows", "cols"))
        values = (transform.findtext("data") or "").split()
        if (rows, cols) != ("4", "4") or len(values) != 16:
            raise BadInput(f"{self.path}: {tag}.transform: expected a 4x4 opencv-matrix (rows, cols, 16 numbers), "
                           f"got rows {rows!r}, cols {cols!r} and {len(values)} numbers")
        self.tags.append(tag)
        self.numbers += values

    def boxes(self) -> XmlBoxes:
        """The kept objects, every transform converted at once; BadInput naming the first with a non-number or a
        non-finite value."""
        integers = np.array(self.integers, dtype=np.int64).reshape(-1, 3)
        try:
            transforms = np.array(self.numbers, dtype=np.float64).reshape(-1, 4, 4)
            bad = np.flatnonzero(~np.isfinite(transforms).all(axis=(1, 2)))
        except ValueError:
            bad = [next(index for index in range(len(self.tags))
                        if not _numbers(self.numbers[16 * index:16 * index + 16]))]
        if len(bad):
            raise BadInput(f"{self.path}: {self.tags[bad[0]]}.transform: expected 16 finite numbers")
        return XmlBoxes(integers[:, 0], integers[:, 1], integers[:, 2], transforms)


def read_scan(path: Path) -> np.ndarray:
    """Velodyne scan ``(N, 4)`` float32 (x, y, z, reflectance; velodyne frame)."""
    return read_scan_records(path, SCAN_FLOATS)
