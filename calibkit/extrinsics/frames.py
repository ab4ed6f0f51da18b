"""Inputs of an extrinsic fit: LiDAR scans and camera images paired into frames, read with clear errors.

Scans: ``.bin`` little-endian float32 records (4 fields x, y, z, reflectance as KITTI-360/Fisheye3DOD; 5 fields
for nuScenes ``.pcd.bin``), ``.npy`` arrays ``(N, >=3)`` (read without pickle), or ``.pcd``/``.ply`` through open3d.
Points are in the LiDAR frame.  Frames pair a scan with an image of the same file stem (``0000000042.bin`` with
``0000000042.png``), the way KITTI-360, Fisheye3DOD and the simulator number their files (``time_pairing`` pairs
them by timestamp instead).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibkit.cli_support import UserError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
SCAN_SUFFIXES = (".bin", ".npy", ".pcd", ".ply")


@dataclass(frozen=True)
class Scan:
    points: np.ndarray      # (N, 3) LiDAR frame, metres
    intensity: np.ndarray   # (N,) reflectance as stored (zeros when the file has none)


@dataclass(frozen=True)
class Frame:
    name: str               # the shared file stem
    scan: Path
    images: tuple[Path, ...]  # one per camera, in camera order


def frame_stem(path: Path) -> str:
    """``0000000042.pcd.bin`` -> ``0000000042``."""
    name = path.name
    for suffix in (".pcd.bin",) + SCAN_SUFFIXES + IMAGE_SUFFIXES:
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def expand(paths, suffixes, what: str) -> list[Path]:
    """Files named by ``paths``: files as given, folders by their files with one of ``suffixes``, sorted."""
    files = []
    for path in map(Path, paths):
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.name.lower().endswith(suffixes))
            if not found:
                raise UserError(f"{path}: no {what} files ({', '.join(suffixes)}) in this folder")
            files.extend(found)
        elif path.is_file():
            files.append(path)
        else:
            raise UserError(f"{path}: no such {what} file or folder")
    return files


def pair_frames(scans, image_sets) -> list[Frame]:
    """Frames from scan paths/folders and one list of image paths/folders per camera, paired by file stem.

    A scan without an image of the same stem in every camera (or an image without its scan) is an error naming
    the file: pairing by position would silently mix up frames."""
    scan_files = {frame_stem(p): p for p in expand(scans, SCAN_SUFFIXES, "scan")}
    cameras = [{frame_stem(p): p for p in expand(images, IMAGE_SUFFIXES, "image")} for images in image_sets]
    for index, images in enumerate(cameras):
        for stem in sorted(set(scan_files) - set(images)):
            raise UserError(f"{scan_files[stem]}: no image of camera {index + 1} pairs with this scan "
                            f"(expected {stem}.png or similar)")
        for stem in sorted(set(images) - set(scan_files)):
            raise UserError(f"{images[stem]}: no LiDAR scan pairs with this image (expected {stem}.bin or similar)")
    return [Frame(stem, scan_files[stem], tuple(images[stem] for images in cameras)) for stem in sorted(scan_files)]


def read_scan(path: Path) -> Scan:
    """A LiDAR scan; missing, truncated or non-finite files are a UserError naming the file."""
    path = Path(path)
    name = path.name.lower()
    if name.endswith(".bin"):
        fields = 5 if name.endswith(".pcd.bin") else 4
        try:
            data = path.read_bytes()
        except OSError as error:
            raise UserError(f"{path}: unreadable scan ({error.strerror})") from None
        if len(data) % (4 * fields):
            raise UserError(f"{path}: truncated scan ({len(data)} bytes, not a multiple of {4 * fields})")
        records = np.frombuffer(data, dtype="<f4").reshape(-1, fields).astype(float)
        points, intensity = records[:, :3], records[:, 3]
    elif name.endswith(".npy"):
        try:
            records = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise UserError(f"{path}: not a readable .npy array ({error})") from None
        if records.ndim != 2 or records.shape[1] < 3:
            raise UserError(f"{path}: points: expected an (N, >=3) array, got shape {records.shape}")
        records = records.astype(float)
        points = records[:, :3]
        intensity = records[:, 3] if records.shape[1] > 3 else np.zeros(len(records))
    elif name.endswith((".pcd", ".ply")):
        import open3d as o3d

        if not path.is_file():
            raise UserError(f"{path}: no such scan file")
        cloud = o3d.io.read_point_cloud(str(path))
        points = np.asarray(cloud.points, dtype=float)
        if not len(points):
            raise UserError(f"{path}: no points could be read from this file")
        intensity = np.asarray(cloud.colors)[:, 0] if cloud.has_colors() else np.zeros(len(points))
    else:
        raise UserError(f"{path}: unsupported scan format (expected {', '.join(SCAN_SUFFIXES)})")
    if not len(points):
        raise UserError(f"{path}: the scan has no points")
    finite = np.isfinite(points).all(axis=1) & np.isfinite(intensity)
    if not finite.all():
        raise UserError(f"{path}: points: {int((~finite).sum())} of {len(points)} records are NaN or infinite")
    return Scan(points, intensity)


def read_image(path: Path, camera) -> np.ndarray:
    """An image as stored, ``(h, w, 3)`` uint8 BGR, checked against the camera's size."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{path}: not a readable image")
    height, width = image.shape[:2]
    if (width, height) != (camera.width, camera.height):
        raise UserError(f"{path}: image is {width}x{height} but the camera model is {camera.width}x{camera.height}")
    return image
