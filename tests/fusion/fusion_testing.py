"""Helpers shared by the fusion tests: a closed-form fisheye rig (independent of calibkit)."""
from __future__ import annotations

import math

import numpy as np
import torch


def equidistant_rays(height: int, width: int, focal: float, fov_deg: float = 190.0):
    """Unit rays ``[h, w, 3]`` and validity of an ideal equidistant fisheye (theta = r / f), centred.

    A closed-form test camera, independent of calibkit: x right, y down, z forward.
    """
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    x = u - (width - 1) / 2
    y = v - (height - 1) / 2
    r = np.hypot(x, y)
    theta = r / focal
    scale = np.where(r > 0, np.sin(theta) / np.maximum(r, 1e-12), 1.0 / focal)
    rays = np.stack([x * scale, y * scale, np.cos(theta)], axis=-1)
    valid = theta <= math.radians(fov_deg) / 2
    return torch.from_numpy(rays), torch.from_numpy(valid)


def lateral_rig(height: int, width: int, focal: float, mount_height: float = 1.5):
    """Two fisheyes looking left (+y) and right (-y): rays ``[2, h, w, 3]``, valid ``[2, h, w]``, cam_to_ego ``[2, 4, 4]``."""
    rays, valid = equidistant_rays(height, width, focal)
    transforms = []
    for side in (1.0, -1.0):
        # camera x (right), y (down), z (forward) in ego axes for a camera facing +y (left) or -y (right)
        rotation = np.array([[side, 0.0, 0.0], [0.0, 0.0, side], [0.0, -1.0, 0.0]]).T
        transform = np.eye(4)
        transform[:3, :3] = rotation
        transform[:3, 3] = [0.2, 0.5 * side, mount_height]
        transforms.append(transform)
    cam_to_ego = torch.from_numpy(np.stack(transforms))
    return rays.expand(2, -1, -1, -1).clone(), valid.expand(2, -1, -1).clone(), cam_to_ego


def surround_rig(height: int, width: int, focal: float, mount_height: float = 1.5):
    """Four fisheyes looking front (+x), left (+y), back (-x) and right (-y), Fisheye3DOD's layout: rays
    ``[4, h, w, 3]``, valid ``[4, h, w]``, cam_to_ego ``[4, 4, 4]``."""
    rays, valid = equidistant_rays(height, width, focal)
    transforms = []
    for yaw in (0.0, math.pi / 2, math.pi, -math.pi / 2):
        forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
        transform = np.eye(4)
        transform[:3, :3] = np.stack([right, [0.0, 0.0, -1.0], forward], axis=1)  # camera x, y, z in ego axes
        transform[:3, 3] = [*(0.5 * forward[:2]), mount_height]
        transforms.append(transform)
    return rays.expand(4, -1, -1, -1).clone(), valid.expand(4, -1, -1).clone(), torch.from_numpy(np.stack(transforms))



def pinhole_rays(height: int, width: int, focal: float):
    """Unit rays ``[h, w, 3]`` of an ideal centred pinhole camera (all valid)."""
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    rays = np.stack([(u - (width - 1) / 2) / focal, (v - (height - 1) / 2) / focal, np.ones_like(u)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return torch.from_numpy(rays), torch.ones(height, width, dtype=torch.bool)


def synthetic_batch(config, batch_size: int = 2, boxes_per_sample: int = 3, points: int = 1500, seed: int = 0):
    """A random batch in the format of :class:`fusion.batch.Batch` for ``config`` (closed-form lateral rig)."""
    from fusion.batch import Batch

    g = torch.Generator().manual_seed(seed)
    grid = config.bev.grid()
    batch = Batch(tokens=[f"sample-{seed}-{b}" for b in range(batch_size)])
    if config.camera is not None:
        width, height = config.camera.input_size
        fw, fh = width // 16, height // 16
        focal = fw / math.radians(190.0)
        cameras = config.camera.num_cameras
        rays, valid, cam_to_ego = (surround_rig if cameras == 4 else lateral_rig)(fh, fw, focal)
        if config.camera.ray_model == "pinhole":
            rays_one, valid_one = pinhole_rays(fh, fw, focal)
            rays, valid = rays_one.expand(cameras, -1, -1, -1).clone(), valid_one.expand(cameras, -1, -1).clone()
        batch.images = torch.rand(batch_size, cameras, 3, height, width, generator=g)
        batch.rays = rays.float().expand(batch_size, -1, -1, -1, -1).clone()
        batch.ray_valid = valid.expand(batch_size, -1, -1, -1).clone()
        batch.cam_to_ego = cam_to_ego.float().expand(batch_size, -1, -1, -1).clone()
    span = torch.tensor([grid.x1 - grid.x0, grid.y1 - grid.y0, 3.0])
    low = torch.tensor([grid.x0, grid.y0, -2.0])
    batch.points = torch.cat([torch.rand(points, 3, generator=g) * span + low, torch.rand(points, 1, generator=g)], 1)
    batch.point_batch = torch.randint(0, batch_size, (points,), generator=g)
    batch.boxes, batch.labels = [], []
    for _ in range(batch_size):
        centre = torch.rand(boxes_per_sample, 3, generator=g) * span * 0.8 + low + 0.1 * span
        size = torch.tensor([4.0, 1.8, 1.6]) * (0.5 + torch.rand(boxes_per_sample, 1, generator=g))
        yaw = (torch.rand(boxes_per_sample, 1, generator=g) - 0.5) * 2 * math.pi
        velocity = torch.randn(boxes_per_sample, 2, generator=g)
        batch.boxes.append(torch.cat([centre, size, yaw, velocity], 1))
        batch.labels.append(torch.arange(boxes_per_sample) % len(config.class_names))
    return batch
