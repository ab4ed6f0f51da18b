"""The units of conversion work shared by the dataset converters: a planned scene, the options, a batch of frames."""
from __future__ import annotations

import collections
import contextlib
import functools
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibkit.cli_support import UserError

IMAGE_MODES = ("link", "copy", "crop")
READ_AHEAD = 2         # frames read ahead of the one being converted
# What a conversion reads once from its source (calibrations, poses, boxes, ...) and its forked workers inherit;
# forgotten before and after every run (converters.pipeline), so a source file fixed between two runs of one
# program (a notebook) is read again.
RUN_CACHES: list = []


def run_cache(maxsize: int):
    """``functools.lru_cache(maxsize)`` whose entries last one conversion run (:data:`RUN_CACHES`)."""
    def decorate(function):
        cached = functools.lru_cache(maxsize=maxsize)(function)
        RUN_CACHES.append(cached)
        return cached
    return decorate


def forget_run_caches() -> None:
    for cache in RUN_CACHES:
        cache.cache_clear()


class BadInput(UserError):
    """Malformed or inconsistent source data; the message names the file (and line or field)."""


def resolved(path: Path) -> Path:
    """``path.resolve()``, with the folder resolved once per folder unless the file itself is a symbolic link."""
    return path.resolve() if path.is_symlink() else resolved_folder(path.parent) / path.name


@run_cache(64)
def resolved_folder(folder: Path) -> Path:
    return folder.resolve()


@dataclass
class SourceRule:
    """The path rule of the running conversion's source (set by :func:`source_rule`, inherited by forked workers):
    every file read lies inside the dataset ``root`` once symbolic links are resolved, unless ``follow_symlinks``."""
    root: Path | None = None
    follow_symlinks: bool = False


SOURCE_RULE = SourceRule()


@contextlib.contextmanager
def source_rule(root: Path, follow_symlinks: bool):
    """Apply the source path rule of ``root`` to every :func:`source_file` inside the ``with`` block."""
    SOURCE_RULE.root, SOURCE_RULE.follow_symlinks = root.resolve(), follow_symlinks
    try:
        yield
    finally:
        SOURCE_RULE.root, SOURCE_RULE.follow_symlinks = None, False


def source_file(path: Path) -> Path:
    """``path``, a file of the source about to be read; BadInput naming it when it (or a folder above it) is a
    symbolic link leading outside the dataset root and ``--follow-symlinks`` was not given."""
    root = SOURCE_RULE.root
    if root is not None and not SOURCE_RULE.follow_symlinks:
        target = resolved(path)
        if not target.is_relative_to(root):
            raise BadInput(f"{path}: a symbolic link to {target}, outside the dataset root {root} (pass "
                           "--follow-symlinks to read it)")
    return path


@dataclass(frozen=True)
class ScenePlan:
    name: str                  # store scene name, unique and stable (sort key of the plan)
    split: str                 # store split name (docs/store-format.md §3.4)
    source: str                # dataset-specific source unit (KITTI-360 sequence, Fisheye3DOD scene folder, ...)
    frames: tuple              # frame keys in time order
    error: str = ""            # bad input of the whole scene found while planning (--skip-bad): nothing to convert
    sweeps: tuple = ()         # frame keys kept as LiDAR sweeps only (dropped by --subsample), in time order

    def sweeps_before(self) -> dict:
        """frame -> the sweeps between the previous frame and it (the sweeps that follow the last frame are not
        kept: no sample follows them)."""
        out, pending, sweeps = {}, [], iter(self.sweeps)
        upcoming = next(sweeps, None)
        for frame in self.frames:
            while upcoming is not None and upcoming < frame:
                pending.append(upcoming)
                upcoming = next(sweeps, None)
            out[frame], pending = tuple(pending), []
        return out


@dataclass(frozen=True)
class Options:
    images: str = "link"       # one of IMAGE_MODES
    crop: tuple[int, int] | None = None   # (w, h) of the stored images when images == "crop"
    skip_bad: bool = False
    calibration: Path | None = None   # camera calibration file replacing a dataset's default model (Dur360BEV)
    follow_symlinks: bool = False     # read source files through symbolic links that leave the dataset root


@dataclass
class FrameBatch:
    """What converting a run of a scene's frames gives the scene's tables (sent back from worker processes)."""
    records: list = field(default_factory=list)   # one dataset-specific record per converted frame, in frame order
    skipped: list = field(default_factory=list)   # {"scene", "frame", "error"} of skipped bad input

    def readable(self, plan: ScenePlan, frames, read, skip_bad: bool):
        """``(frame, read(frame))`` for each of ``frames`` whose inputs read without BadInput; with ``skip_bad`` the
        others are listed in ``skipped``, without it the first BadInput stops. The next frames are read ahead on a
        thread (file reads and image decoding release the GIL), so reading overlaps the caller's work."""
        with ThreadPoolExecutor(1, thread_name_prefix="frame-reader") as reader:
            ahead = collections.deque(reader.submit(read, frame) for frame in frames[:READ_AHEAD])
            for index, frame in enumerate(frames):
                future = ahead.popleft()
                if index + READ_AHEAD < len(frames):
                    ahead.append(reader.submit(read, frames[index + READ_AHEAD]))
                try:
                    inputs = future.result()
                except BadInput as error:
                    if not skip_bad:
                        for pending in ahead:
                            pending.cancel()
                        raise
                    self.skipped.append({"scene": plan.name, "frame": frame, "error": str(error)})
                    continue
                yield frame, inputs


def repeated(keys) -> tuple | None:
    """``(key, count)`` of the first of ``keys`` (in their order) that occurs more than once; None when all differ.
    Duplicates in a source (an object, label, frame or index listed twice) are refused with it, never merged."""
    counts = collections.Counter(keys)
    return next(((key, counts[key]) for key in counts if counts[key] > 1), None)


def read_text(path: Path) -> str:
    """The UTF-8 text of a source file (a leading byte-order mark dropped); BadInput naming it when it is missing,
    unreadable or not UTF-8."""
    try:
        return source_file(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise BadInput(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError) as error:
        raise BadInput(f"{path}: unreadable ({error})") from None


def read_json(path: Path, what: str, missing: str | None = None):
    """The JSON document in ``path``; a missing or unreadable file is a UserError naming it and ``what`` it is."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: {missing or 'missing ' + what}") from None
    except (OSError, ValueError) as error:
        raise UserError(f"{path}: unreadable {what} ({error})") from None


def read_scan_records(path: Path, fields: int) -> np.ndarray:
    """A LiDAR file of little-endian float32 records -> ``(N, fields)``; missing, unreadable, empty, truncated or
    non-finite scans are BadInput naming the file."""
    try:
        data = source_file(path).read_bytes()
    except FileNotFoundError:
        raise BadInput(f"{path}: missing scan") from None
    except OSError as error:
        raise BadInput(f"{path}: unreadable scan ({error.strerror})") from None
    if not data:
        raise BadInput(f"{path}: empty scan (0 bytes)")
    if len(data) % (4 * fields):
        raise BadInput(f"{path}: truncated scan ({len(data)} bytes, not a multiple of {4 * fields})")
    records = np.frombuffer(data, dtype="<f4").reshape(-1, fields)
    if not np.all(np.isfinite(records)):
        raise BadInput(f"{path}: scan holds non-finite values")
    return records
