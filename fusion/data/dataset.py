"""Frames of a store split as :class:`fusion.batch.Sample` (ego frame), with geometry-consistent augmentation.

Each camera image is cut to a full-width band of the network's aspect ratio (``band_centre`` = its vertical centre as
a fraction of the height), resized to ``camera.input_size``, and described by the feature-level ray table of that
crop/resize (calibkit). A pre-cropped image (store record ``image_crop``) is a window of its source image: its crop
is shifted by the window's origin and the table is built on the source image, whose calibration the record keeps.

Training augmentation: one ego-frame similarity ``A`` (flip y, rotate about z, scale) applied to the points, the
boxes *and* every camera-to-ego transform, so that lifted camera features land where the augmented LiDAR and boxes
are; per image, a random zoom and shift of the crop window, a horizontal flip and a turn about the image centre
(one pixel affine resamples the image and gives each feature pixel the ray of the source pixel it now shows,
:mod:`fusion.geometry.image_warp`), and a colour jitter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from fusion.batch import Sample
from fusion.config import DetectorConfig
from fusion.data.poses import boxes_to_ego
from fusion.data.store import StoreError, StoreIndex, calibkit_camera
from fusion.geometry.image_warp import flip_rotate, warp_image
from fusion.geometry.rays import feature_ray_table, pinhole_approximation, warped_feature_rays
from fusion.models.image_backbone import ImageBackbone
from fusion.training.loop import FrameDataset


@dataclass(frozen=True)
class Augmentation:
    """Ranges of the random BEV similarity, the image window's zoom / shift / flip / turn (``image_rotation``: the
    largest turn in radians; 0 draws none) and the colour jitter (training only)."""

    max_rotation: float = math.pi / 4
    scale: tuple[float, float] = (0.95, 1.05)
    flip: bool = True
    brightness: float = 0.2
    contrast: float = 0.2
    image_zoom: tuple[float, float] = (1.0, 1.2)
    image_shift: float = 0.05
    image_flip: bool = True
    image_rotation: float = 0.0


def band_crop(width: int, height: int, input_size: tuple[int, int], centre: float) -> tuple[int, int, int, int]:
    """Full-width ``(x0, y0, w, h)`` band with the aspect of ``input_size`` centred at ``centre * height``."""
    band = min(height, round(width * input_size[1] / input_size[0]))
    top = int(round(min(max(centre * height - band / 2, 0), height - band)))
    return 0, top, width, band


def augment_window(rng: np.random.Generator, band: tuple[int, int, int, int], width: int, height: int,
                   options: Augmentation) -> tuple[int, int, int, int]:
    """Random ``(x0, y0, w, h)``: ``band`` zoomed by a factor in ``image_zoom`` (the window shrinks; never beyond
    the image) and shifted by up to ``image_shift`` of its size, kept inside the ``width x height`` image."""
    x0, y0, w, h = band
    zoom = max(rng.uniform(*options.image_zoom), w / width, h / height)
    new_w, new_h = max(1, round(w / zoom)), max(1, round(h / zoom))
    centre_x = x0 + w / 2 + rng.uniform(-1, 1) * options.image_shift * new_w
    centre_y = y0 + h / 2 + rng.uniform(-1, 1) * options.image_shift * new_h
    left = int(round(min(max(centre_x - new_w / 2, 0), width - new_w)))
    top = int(round(min(max(centre_y - new_h / 2, 0), height - new_h)))
    return left, top, new_w, new_h


def similarity(rng: np.random.Generator, options: Augmentation) -> np.ndarray:
    """Random 4x4 ego transform ``scale * R_z(angle) * flip_y``."""
    flip = np.diag([1.0, -1.0 if options.flip and rng.random() < 0.5 else 1.0, 1.0])
    angle = rng.uniform(-options.max_rotation, options.max_rotation)
    c, s = math.cos(angle), math.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    transform = np.eye(4)
    transform[:3, :3] = rng.uniform(*options.scale) * rotation @ flip
    return transform


def transform_boxes(boxes: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Apply an ego similarity (``s R`` with an optional y flip) to ``[M, 9]`` boxes."""
    linear = transform[:3, :3]
    scale = abs(np.linalg.det(linear)) ** (1 / 3)
    out = boxes.copy()
    out[:, :3] = boxes[:, :3] @ linear.T + transform[:3, 3]
    out[:, 3:6] = boxes[:, 3:6] * scale
    heading = np.stack([np.cos(boxes[:, 6]), np.sin(boxes[:, 6])], 1) @ linear[:2, :2].T
    out[:, 6] = np.arctan2(heading[:, 1], heading[:, 0])
    out[:, 7:9] = boxes[:, 7:9] @ linear[:2, :2].T
    return out


def read_points(path: Path) -> np.ndarray:
    """``[P, 5]`` float32 (x, y, z, intensity, ring) of a ``.pcd.bin`` (docs/store-format.md §3.2)."""
    try:
        raw = np.fromfile(path, dtype="<f4")
    except OSError:
        raise StoreError(f"{path}: LiDAR file missing") from None
    if raw.size % 5 or not raw.size:
        raise StoreError(f"{path}: {raw.size} floats is not a whole, non-zero number of 5-float points")
    if not np.all(np.isfinite(raw)):
        raise StoreError(f"{path}: LiDAR points hold non-finite values")
    return raw.reshape(-1, 5)


class StoreDataset(FrameDataset):
    """Args:
        root: store dataroot; split: custom split name in ``splits.json`` (or None with ``tokens``).
        config: the detector config (classes, camera input size, ray model).
        category_map: store category -> class name; default: the eval preset of ``config.dataset`` (identity if
            it has none).
        augment: training augmentation, or None.
        band_centre: vertical centre of the image band, as a fraction of the image height.
        tokens: explicit sample tokens instead of a split.
    """

    def __init__(self, root: str | Path, split: str | None, config: DetectorConfig, category_map: dict | None = None,
                 augment: Augmentation | None = None, band_centre: float = 0.5, tokens: list[str] | None = None):
        self.index = StoreIndex(root)
        if tokens is not None:
            unknown = [t for t in tokens if t not in self.index.samples]
            if unknown:
                raise StoreError(f"{self.index.folder / 'sample.json'}: no sample with token {unknown[0]!r}")
            self.tokens = list(tokens)
        else:
            self.tokens = self.index.split(split)
        if not self.tokens:
            raise StoreError(f"{self.index.folder / 'splits.json'}: split {split!r} has no samples")
        self.config = config
        if category_map is None:
            from eval.api import resolve_config

            category_map = dict(resolve_config(config.dataset).category_map)
        self.category_map = category_map
        self.augment = augment
        self.band_centre = band_centre
        self._cameras: dict[str, object] = {}

    def __len__(self) -> int:
        return len(self.tokens)

    def _camera(self, record):
        key = record.channel + repr(sorted(record.camera_model.items(), key=str))
        if key not in self._cameras:
            camera = calibkit_camera(record.camera_model, f"{self.index.folder / 'calibrated_sensor.json'} "
                                                          f"({record.channel})")
            self._cameras[key] = pinhole_approximation(camera) if self.config.camera.ray_model == "pinhole" \
                else camera
        return self._cameras[key]

    def load(self, index: int, seed: int) -> Sample:
        frame = self.index.frame(self.tokens[index])
        rng = np.random.default_rng(seed)
        transform = similarity(rng, self.augment) if self.augment else np.eye(4)
        points = read_points(frame.lidar_file)[:, :4].astype(np.float64)
        ego_from_lidar = transform @ frame.lidar_to_ego
        points[:, :3] = points[:, :3] @ ego_from_lidar[:3, :3].T + ego_from_lidar[:3, 3]
        names = [self.category_map.get(c, c) for c in frame.categories]
        keep = [i for i, name in enumerate(names) if name in self.config.class_names]
        boxes = boxes_to_ego([frame.annotations[i] for i in keep], frame.velocities[keep], frame.ego_to_global)
        boxes = transform_boxes(boxes, transform)
        labels = [self.config.class_names.index(names[i]) for i in keep]
        sample = Sample(frame.token, points=torch.from_numpy(points).float(), boxes=torch.from_numpy(boxes).float(),
                        labels=torch.tensor(labels, dtype=torch.long))
        if self.config.camera is not None:
            self._add_cameras(sample, frame, transform, rng)
        return sample

    def _add_cameras(self, sample: Sample, frame, transform: np.ndarray, rng: np.random.Generator) -> None:
        cam = self.config.camera
        if len(frame.cameras) < cam.num_cameras:
            raise StoreError(f"{self.index.folder}: sample {frame.token!r} has {len(frame.cameras)} cameras, the config "
                             f"needs {cam.num_cameras}")
        images, rays, valid, to_ego = [], [], [], []
        for record in frame.cameras[: cam.num_cameras]:
            image = cv2.imread(str(record.filename), cv2.IMREAD_COLOR)
            if image is None:
                raise StoreError(f"{record.filename}: image missing or unreadable")
            height, width = image.shape[:2]
            source_size, (dx, dy) = (width, height), (0, 0)
            if record.window is not None:
                if (width, height) != record.window[2:]:
                    raise StoreError(f"{record.filename}: image is {width}x{height}, its record's image_crop window "
                                     f"is {record.window[2]}x{record.window[3]}")
                source_size, (dx, dy) = record.source_size, record.window[:2]
            crop = band_crop(width, height, cam.input_size, self.band_centre)
            warp = None
            if self.augment:
                crop = augment_window(rng, crop, width, height, self.augment)
                flip = self.augment.image_flip and rng.random() < 0.5
                limit = self.augment.image_rotation
                warp = flip_rotate(cam.input_size, flip, rng.uniform(-limit, limit) if limit else 0.0)
            x0, y0, w, h = crop
            patch = cv2.resize(image[y0:y0 + h, x0:x0 + w], cam.input_size, interpolation=cv2.INTER_AREA)
            patch = cv2.cvtColor(patch, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0
            source_crop = (x0 + dx, y0 + dy, w, h)
            if warp is None:
                table, mask = feature_ray_table(self._camera(record), source_size, source_crop, cam.input_size,
                                                ImageBackbone.stride)
            else:
                contrast = 1 + rng.uniform(-self.augment.contrast, self.augment.contrast)
                brightness = rng.uniform(-self.augment.brightness, self.augment.brightness)
                patch = np.clip((patch - 0.5) * contrast + 0.5 + brightness, 0.0, 1.0)
                if not np.array_equal(warp, np.eye(3)):
                    patch = warp_image(patch, warp)
                table, mask = warped_feature_rays(self._camera(record), source_size, source_crop, cam.input_size,
                                                  ImageBackbone.stride, warp)
            images.append(torch.from_numpy(patch).permute(2, 0, 1))
            rays.append(table)
            valid.append(mask)
            to_ego.append(torch.from_numpy(transform @ record.cam_to_ego).float())
        sample.images, sample.rays = torch.stack(images), torch.stack(rays)
        sample.ray_valid, sample.cam_to_ego = torch.stack(valid), torch.stack(to_ego)
