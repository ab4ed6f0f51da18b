"""Image augmentation keeps the ray tables true: a box corner drawn into the source image is found, in the augmented
network input, exactly where the augmented sample's ray table says that corner's ray is."""
import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from fusion.configs import build_config
from fusion.data.dataset import Augmentation, StoreDataset, band_crop
from fusion.data.store import calibkit_camera
from fusion_store import write_store

STRIDE = 16
# colour jitter off, so that the marker's brightness is the image's own; the geometric augmentations at defaults
IMAGE_ONLY = Augmentation(brightness=0.0, contrast=0.0)


def box_corners(box: np.ndarray) -> np.ndarray:
    """``[8, 3]`` corners of one ``(x, y, z, l, w, h, yaw, ...)`` box."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    local = signs * box[3:6] / 2
    c, s = np.cos(box[6]), np.sin(box[6])
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return local @ rotation.T + box[:3]


def camera_directions(points: np.ndarray, cam_to_ego: np.ndarray) -> np.ndarray:
    """Unit directions of ego points in a camera frame (``cam_to_ego`` may carry the augmentation's scale)."""
    local = (np.column_stack([points, np.ones(len(points))]) @ np.linalg.inv(cam_to_ego).T)[:, :3]
    return local / np.linalg.norm(local, axis=1, keepdims=True)


def ray_at(rays: np.ndarray, u: float, v: float) -> np.ndarray:
    """Bilinear ray of a feature table ``[h, w, 3]`` at network-input pixel ``(u, v)`` (feature centres at
    ``(j + 0.5) * STRIDE - 0.5``)."""
    fx, fy = (u + 0.5) / STRIDE - 0.5, (v + 0.5) / STRIDE - 0.5
    j, i = int(np.clip(np.floor(fx), 0, rays.shape[1] - 2)), int(np.clip(np.floor(fy), 0, rays.shape[0] - 2))
    a, b = fx - j, fy - i
    ray = ((1 - a) * (1 - b) * rays[i, j] + a * (1 - b) * rays[i, j + 1] + (1 - a) * b * rays[i + 1, j]
           + a * b * rays[i + 1, j + 1])
    return ray / np.linalg.norm(ray)


def angle_deg(ray: np.ndarray, directions: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(directions @ ray, -1, 1))).min())


@pytest.fixture(scope="module")
def marked_store(tmp_path_factory):
    """The test store with sample 1's images replaced by black frames carrying one white disc each, drawn at the
    projection of the box corner nearest the middle of the network's band; returns (root, config, corners)."""
    root = tmp_path_factory.mktemp("marked")
    write_store(root, cars=8)
    config = build_config("ga_hf_c", "kitti360", "small")
    dataset = StoreDataset(root, "toy_all", config)
    plain = dataset.load(1, seed=0)
    frame = dataset.index.frame(dataset.tokens[1])
    corners = np.concatenate([box_corners(b) for b in plain.boxes.double().numpy()])
    for n, record in enumerate(frame.cameras[:2]):
        camera = calibkit_camera(record.camera_model, record.channel)
        uv, valid = camera.project(camera_directions(corners, record.cam_to_ego))
        uv = np.asarray(uv)
        x0, y0, w, h = band_crop(record.width, record.height, config.camera.input_size, 0.5)
        inside = np.asarray(valid) & (uv[:, 0] > x0 + 0.15 * w) & (uv[:, 0] < x0 + 0.85 * w) \
            & (uv[:, 1] > y0 + 0.25 * h) & (uv[:, 1] < y0 + 0.75 * h)
        assert inside.any(), f"no box corner projects into the middle of {record.channel}'s band"
        centre = np.array([x0 + w / 2, y0 + h / 2])
        best = np.flatnonzero(inside)[np.argmin(np.linalg.norm(uv[inside] - centre, axis=1))]
        image = np.zeros((record.height, record.width, 3), np.uint8)
        cv2.circle(image, (int(round(uv[best, 0] * 16)), int(round(uv[best, 1] * 16))), 5 * 16, (255, 255, 255), -1,
                   cv2.LINE_AA, shift=4)
        record.filename.write_bytes(cv2.imencode(".png", image)[1].tobytes())  # lossless, whatever the name says
    return root, config


def marker_centre(image: torch.Tensor) -> tuple[float, float] | None:
    """Intensity-weighted centre ``(u, v)`` of the bright disc in ``[3, H, W]``, None when it was cropped away."""
    weight = image.double().mean(0).numpy()
    if weight.max() < 0.5:
        return None
    rows, cols = np.indices(weight.shape)
    return float((weight * cols).sum() / weight.sum()), float((weight * rows).sum() / weight.sum())


@pytest.mark.parametrize("rotation", [0.0, math.radians(20)])
def test_augmented_box_corners_land_on_their_rays(marked_store, rotation):
    root, config = marked_store
    plain = StoreDataset(root, "toy_all", config).load(1, seed=0)
    augmented_set = StoreDataset(root, "toy_all", config, augment=replace(IMAGE_ONLY, image_rotation=rotation))
    unturned_set = StoreDataset(root, "toy_all", config, augment=IMAGE_ONLY)
    checked, flipped, stale_errors, turns = 0, 0, [], []
    for seed in range(12):
        sample = augmented_set.load(1, seed=seed)
        unturned = unturned_set.load(1, seed=seed)  # the same window and flip, not turned
        corners = np.concatenate([box_corners(b) for b in sample.boxes.double().numpy()])
        for n in range(2):
            found = marker_centre(sample.images[n])
            if found is None:
                continue
            directions = camera_directions(corners, sample.cam_to_ego[n].double().numpy())
            error = angle_deg(ray_at(sample.rays[n].double().numpy(), *found), directions)
            assert error < 1.0, f"seed {seed} camera {n}: marker {error:.2f} deg from the nearest corner ray"
            stale_errors.append(angle_deg(ray_at(plain.rays[n].double().numpy(), *found), directions))
            flipped += bool(sample.rays[n][:, -1, 0].mean() < sample.rays[n][:, 0, 0].mean())  # x points left
            turns.append(marker_centre(unturned.images[n]) != found)
            checked += 1
    assert checked >= 16  # most windows keep the marker
    assert flipped >= 1  # flips happened ...
    assert max(stale_errors) > 5.0  # ... and the un-augmented table would have put the corners elsewhere
    assert any(turns) == (rotation > 0)  # the turn moved the marker (and the rays followed it)


def test_validation_samples_are_not_image_augmented(marked_store):
    root, config = marked_store
    first = StoreDataset(root, "toy_all", config).load(1, seed=0)
    second = StoreDataset(root, "toy_all", config).load(1, seed=7)
    torch.testing.assert_close(first.images, second.images)
    torch.testing.assert_close(first.rays, second.rays)
