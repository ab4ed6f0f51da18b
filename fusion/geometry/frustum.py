"""Camera frustum geometry: lifted points along each feature pixel's ray and their BEV cell index.

Frustum points are ``P[n, d, i, j] = R_n (depth_d * ray[n, i, j]) + t_n`` in the ego frame, with ``R_n, t_n`` the
camera-to-ego transform. For unit rays the depth is the range along the ray (fisheye-safe); for rays rescaled to
``z = 1`` (:func:`fusion.geometry.rays.z_depth_rays`) it is the pinhole z-depth.
"""
from __future__ import annotations

import torch

from fusion.geometry.grids import BEVGrid


def depth_values(start: float, stop: float, step: float) -> torch.Tensor:
    """Depth of each bin ``[D]``: ``start, start + step, ...`` below ``stop`` (BEVFusion's ``dbound``)."""
    count = round((stop - start) / step)
    if count < 1 or abs((stop - start) / step - count) > 1e-6:
        raise ValueError(f"depth bins [{start}, {stop}) are not a whole number of {step} steps")
    return start + step * torch.arange(count, dtype=torch.float64)


def frustum_points(rays: torch.Tensor, cam_to_ego: torch.Tensor, depths: torch.Tensor) -> torch.Tensor:
    """Ego-frame points of every depth bin of every feature pixel.

    Args:
        rays: ``[N, h, w, 3]`` rays in the camera frame.
        cam_to_ego: ``[N, 4, 4]`` camera-to-ego transforms.
        depths: ``[D]`` depth values.

    Returns:
        ``[N, D, h, w, 3]`` points in the ego frame.
    """
    rotation = cam_to_ego[:, :3, :3]
    translation = cam_to_ego[:, :3, 3]
    directions = torch.einsum("nab,nhwb->nhwa", rotation, rays)
    return depths[None, :, None, None, None] * directions[:, None] + translation[:, None, None, None, :]


def splat_index(rays: torch.Tensor, valid: torch.Tensor, cam_to_ego: torch.Tensor, depths: torch.Tensor,
                grid: BEVGrid) -> torch.Tensor:
    """Flat cell index of every lifted point of one sample's cameras.

    Args:
        rays: ``[N, h, w, 3]``; valid: ``[N, h, w]``; cam_to_ego: ``[N, 4, 4]``; depths: ``[D]``.
        grid: the BEV grid the points are pooled into.

    Returns:
        ``[N*D*h*w]`` long, in the order of ``[N, D, h, w]``; points that are invalid or outside the grid get the
        extra "discard" cell ``grid.num_cells``.
    """
    points = frustum_points(rays.double(), cam_to_ego.double(), depths.double().to(rays.device))
    index, inside = grid.cell_index(points)
    keep = inside & valid[:, None, :, :]
    return torch.where(keep, index, torch.full_like(index, grid.num_cells)).reshape(-1)
