"""Scans paired with images by timestamp (``fit-extrinsics --timestamps``) instead of by file stem.

KITTI-360 and Dur360BEV keep one ``timestamps.txt`` per sensor, one line per file in sorted file order
(``2013-05-28 08:46:02.826409000``; an empty line is a dropped frame), beside the data folder
(``velodyne_points/timestamps.txt`` for ``velodyne_points/data/``) or inside it.  Each scan pairs with the nearest
image of every camera within a tolerance, an image with at most one scan (the nearest); scans or images left
unpaired are reported, and nothing pairing at all is an error naming the folders.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from calibkit.cli_support import UserError
from calibkit.extrinsics.frames import IMAGE_SUFFIXES, SCAN_SUFFIXES, Frame, expand, frame_stem
from calibkit.io.timestamps import parse_timestamps

TIMESTAMPS = "timestamps.txt"


def stamped_files(folder, suffixes, what: str) -> tuple[list[Path], np.ndarray]:
    """The sorted ``what`` files of ``folder`` and their stamps ``(N,)`` in seconds (NaN: no stamp), from the
    folder's ``timestamps.txt`` or the one beside it; a missing file or a count mismatch is a UserError."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: --timestamps needs a folder of {what} files with its {TIMESTAMPS}")
    files = expand([folder], suffixes, what)
    found = [path for path in (folder / TIMESTAMPS, folder.parent / TIMESTAMPS) if path.is_file()]
    if not found:
        raise UserError(f"{folder}: no {TIMESTAMPS} in this folder or beside it (--timestamps)")
    try:
        stamps = parse_timestamps(found[0].read_text(encoding="utf-8-sig"), found[0])
    except (OSError, UnicodeDecodeError) as error:
        raise UserError(f"{found[0]}: unreadable ({error})") from None
    except ValueError as error:
        raise UserError(str(error)) from None
    if len(stamps) != len(files):
        raise UserError(f"{found[0]}: {len(stamps)} timestamps for {len(files)} {what} files in {folder} "
                        f"(one line per file, in sorted file order)")
    return files, np.array([np.nan if stamp is None else stamp * 1e-6 for stamp in stamps])


def nearest(times: np.ndarray, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index ``(N,)`` into ``candidates`` ``(K,)`` of the nearest stamp to each of ``times`` ``(N,)`` and the
    absolute offset ``(N,)`` (inf where a stamp is NaN or there is no candidate)."""
    valid = np.nonzero(np.isfinite(candidates))[0]
    index, offset = np.zeros(len(times), int), np.full(len(times), np.inf)
    if not len(valid):
        return index, offset
    order = valid[np.argsort(candidates[valid])]
    sorted_times = candidates[order]
    position = np.searchsorted(sorted_times, np.nan_to_num(times, nan=0.0))
    for side in (np.clip(position - 1, 0, len(order) - 1), np.clip(position, 0, len(order) - 1)):
        distance = np.abs(sorted_times[side] - times)
        better = distance < offset   # NaN times never compare better
        index[better], offset[better] = order[side[better]], distance[better]
    return index, offset


def one_to_one(index: np.ndarray, offset: np.ndarray, tolerance: float) -> np.ndarray:
    """``(N,)`` chosen candidate per time, -1 where none lies within ``tolerance`` or a nearer time took it."""
    chosen, taken = np.full(len(index), -1), set()
    for row in np.argsort(offset, kind="stable"):
        if offset[row] <= tolerance and index[row] not in taken:
            chosen[row] = index[row]
            taken.add(int(index[row]))
    return chosen


def _single_folder(paths, option: str) -> Path:
    if len(paths) != 1:
        raise UserError(f"{option}: --timestamps pairs one folder per sensor, got {len(paths)} paths")
    return Path(paths[0])


def pair_by_time(scans, image_sets, tolerance_s: float) -> tuple[list[Frame], list[str]]:
    """Frames from one scan folder and one image folder per camera paired by timestamp within ``tolerance_s``,
    and notes on what stayed unpaired."""
    if not (np.isfinite(tolerance_s) and tolerance_s > 0):
        raise UserError(f"--max-offset-ms: expected a positive number, got {1e3 * tolerance_s:g}")
    scan_folder = _single_folder(scans, "--lidar")
    scan_files, scan_times = stamped_files(scan_folder, SCAN_SUFFIXES, "scan")
    keep, chosen, image_lists, notes = np.ones(len(scan_files), bool), [], [], []
    for camera, images in enumerate(image_sets, 1):
        image_folder = _single_folder(images, "--images")
        image_files, image_times = stamped_files(image_folder, IMAGE_SUFFIXES, "image")
        index, offset = nearest(scan_times, image_times)
        pick = one_to_one(index, offset, tolerance_s)
        if not np.any(pick >= 0):
            closest = f"{1e3 * offset.min():.0f} ms" if np.isfinite(offset).any() else "no stamps"
            raise UserError(f"{scan_folder} and {image_folder}: no scan pairs with an image of camera {camera} by "
                            f"timestamp within {1e3 * tolerance_s:g} ms (nearest: {closest}); check the folders "
                            f"or --max-offset-ms")
        unpaired_images = sorted(set(range(len(image_files))) - set(pick[pick >= 0].tolist()))
        if unpaired_images:
            notes.append(f"--timestamps: {len(unpaired_images)} image(s) of camera {camera} pair with no scan "
                         f"within {1e3 * tolerance_s:g} ms (first: {image_files[unpaired_images[0]]})")
        keep &= pick >= 0
        chosen.append(pick)
        image_lists.append(image_files)
    unpaired = np.nonzero(~keep)[0]
    if len(unpaired) == len(scan_files):
        raise UserError(f"{scan_folder}: no scan pairs with an image of every camera by timestamp within "
                        f"{1e3 * tolerance_s:g} ms")
    if len(unpaired):
        notes.append(f"--timestamps: {len(unpaired)} scan(s) pair with no image of every camera within "
                     f"{1e3 * tolerance_s:g} ms, left out (first: {scan_files[unpaired[0]]})")
    frames = [Frame(frame_stem(scan_files[s]), scan_files[s],
                    tuple(files[pick[s]] for files, pick in zip(image_lists, chosen))) for s in np.nonzero(keep)[0]]
    return frames, notes
