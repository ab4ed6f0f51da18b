"""Readers of the KITTI-360 files a conversion needs (docs/store-format.md §4.1-§4.2, §4.4), read-only.

Every reader raises :class:`BadInput` naming the file (and line or field) on malformed content.
Frames: poses are T_world<-pose (FRD IMU, 4x4); boxes are world-frame ``transform`` matrices [R diag(l, w, h) | T].
"""
from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibkit.io.timestamps import parse_timestamps
from converters.work import BadInput, read_scan_records, read_text, source_file

WINDOW = re.compile(r"^data_3d_semantics/train/(?P<seq>[A-Za-z0-9_]+)/static/(?P<start>\d+)_(?P<end>\d+)\.ply$")
XML_HEAD = re.compile(rb"\s*(?P<declaration><\?xml[^>]*\?>)?\s*<[A-Za-z_][^<>]*>")
UTF8_COMPATIBLE = re.compile(rb"""encoding\s*=\s*["'](utf-8|us-ascii|ascii)["']""", re.IGNORECASE)
LINE_ELEMENT = re.compile(rb"\n<[A-Za-z_]")   # OpenCV's FileStorage writes the root's children unindented
MIN_PART_BYTES = 1 << 20                       # bbox_parts: no part smaller than this
# Timestamps are local clock strings without a zone; they are read as UTC so that the store does not depend on the
# converting machine's time zone (FishBEVOD uses the machine's zone, docs/store-format.md §4.2) [inferred].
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
    kitti_id: np.ndarray      # (K,) int64 semanticId (= kittiId, docs/store-format.md §4.4)
    instance_id: np.ndarray   # (K,) int64
    timestamp: np.ndarray     # (K,) int64 frame, -1 for static objects
    transform: np.ndarray     # (K, 4, 4) float64 world <- unit cube

    def __len__(self) -> int:
        return len(self.kitti_id)

    def subset(self, keep: np.ndarray) -> XmlBoxes:
        """The objects selected by ``keep`` (a (K,) mask or indices), in file order."""
        return XmlBoxes(self.kitti_id[keep], self.instance_id[keep], self.timestamp[keep], self.transform[keep])

    @staticmethod
    def joined(parts: list[XmlBoxes]) -> XmlBoxes:
        """The objects of ``parts`` (runs of one file, :func:`bbox_parts`) in their order."""
        return XmlBoxes(*(np.concatenate([getattr(part, name) for part in parts])
                          for name in ("kitti_id", "instance_id", "timestamp", "transform")))


def read_timestamps(path: Path) -> list[int | None]:
    """Microseconds since the epoch per line (frame); None for an empty line (dropped frame)."""
    try:
        return parse_timestamps(read_text(path), path)
    except ValueError as error:
        raise BadInput(str(error)) from None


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
            window = Window(split, match["seq"], int(match["start"]), int(match["end"]))
            listed = next((w for w in windows if (w.sequence, w.start, w.end) == (window.sequence, window.start,
                                                                                window.end)), None)
            if listed is not None:
                raise BadInput(f"{path}:{number}: window {window.sequence} {window.start}-{window.end} is listed "
                               f"twice (also in the {listed.split} list)")
            windows.append(window)
    return windows


def read_bboxes(path: Path, part: tuple[int, int] | None = None) -> XmlBoxes:
    """Every child of the root with a ``transform`` (others are skipped, as ``Annotation3D`` does); with ``part``
    only the children in that byte range of :func:`bbox_parts`, read as a document of their own. Only end events
    are read and each object is cleared once taken, so memory stays that of the fields kept, not of the document
    tree; the numbers are converted all at once."""
    objects = _ObjectTexts(path)
    try:
        transform = None
        for _, element in ElementTree.iterparse(source_file(path) if part is None else _part_document(path, part)):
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


def bbox_parts(path: Path, count: int) -> list[tuple[int, int] | None]:
    """Byte ranges that split the root's children into up to ``count`` runs of about equal size (at least
    ``MIN_PART_BYTES``), each cut before a line that starts an element, for :func:`read_bboxes` in parallel; ``[None]``
    (the whole file) when it is small or does not start with the root tag (after an optional declaration of a
    UTF-8 compatible encoding). A cut is only a guess: a range that is not well-formed content of the root fails
    to read, and every range reads well-formed only when all cuts lie between the root's children, so that the
    runs together are exactly the file's children."""
    try:
        data = path.read_bytes() if count > 1 and path.stat().st_size >= 2 * MIN_PART_BYTES else b""
    except OSError:
        data = b""
    bounds = _content_bounds(data)
    if bounds is None:
        return [None]
    start, end = bounds
    count = min(count, (end - start) // MIN_PART_BYTES)
    cuts = [start]
    for k in range(1, count):
        cut = LINE_ELEMENT.search(data, max(cuts[-1], start + (end - start) * k // count), end)
        if cut is None:
            break
        cuts.append(cut.start() + 1)
    return list(zip(cuts, cuts[1:] + [end])) if len(cuts) > 1 else [None]


def _content_bounds(data: bytes) -> tuple[int, int] | None:
    """Where the root's content starts (after its start tag) and ends (at the file's last end tag), when the file
    starts with the root tag after an optional declaration of a UTF-8 compatible encoding; None otherwise."""
    head = XML_HEAD.match(data)
    declaration = (head["declaration"] or b"") if head else b""
    if head is None or b"encoding" in declaration and not UTF8_COMPATIBLE.search(declaration):
        return None
    tail = data.rfind(b"</")
    return (head.end(), tail) if tail >= head.end() else None


def _part_document(path: Path, part: tuple[int, int]) -> io.BytesIO:
    """The file with only the root's children in ``part`` (:func:`bbox_parts`)."""
    data = source_file(path).read_bytes()
    bounds = _content_bounds(data)
    if bounds is None:
        raise BadInput(f"{path}: changed while being read")
    return io.BytesIO(data[:bounds[0]] + data[part[0]:part[1]] + data[bounds[1]:])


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
