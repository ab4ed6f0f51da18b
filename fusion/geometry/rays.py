"""Per-camera ray tables at feature-map resolution, built through calibkit (fusion never unprojects itself).

A feature pixel ``(j, i)`` of a stride-``s`` map over an input image made by ``crop`` then ``resize`` covers the
input pixels ``[j*s, (j+1)*s)``; its centre in input pixels is ``(j + 0.5)*s - 0.5``. That is exactly calibkit's
resize rule ``c' = (c + 0.5)*f - 0.5`` with ``f = 1/s`` composed with the image resize, so the feature-level table is
``calibkit.ray_table(camera, image_size, crop, resize=(input_w / s, input_h / s))``.
"""
from __future__ import annotations

import numpy as np
import torch


def feature_size(input_size: tuple[int, int], stride: int) -> tuple[int, int]:
    """``(w, h)`` of the stride-``stride`` feature map of an input image of size ``(w, h)``."""
    width, height = input_size
    if width % stride or height % stride:
        raise ValueError(f"input size {width}x{height} is not a multiple of the feature stride {stride}")
    return width // stride, height // stride


def feature_ray_table(camera, image_size: tuple[int, int], crop, input_size: tuple[int, int],
                      stride: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit rays of the feature pixels of one camera.

    Args:
        camera: a calibkit camera (MEI, OCam, ...).
        image_size: ``(W, H)`` of the raw image.
        crop: ``(x0, y0, w, h)`` cut from the raw image, or None.
        input_size: ``(w, h)`` the crop was resized to (the network input).
        stride: feature stride of the image backbone.

    Returns:
        rays ``[h/stride, w/stride, 3]`` float32 unit rays in the camera frame (x right, y down, z forward) and
        valid ``[h/stride, w/stride]`` bool.
    """
    import calibkit

    table = calibkit.ray_table(camera, image_size=tuple(image_size), crop=None if crop is None else tuple(crop),
                               resize=feature_size(input_size, stride))
    rays = torch.tensor(np.asarray(table.rays, dtype=np.float32))  # a copy: calibkit's tables are read-only
    valid = torch.tensor(np.asarray(table.valid, dtype=bool))
    return rays, valid


def warped_feature_rays(camera, image_size: tuple[int, int], crop, input_size: tuple[int, int], stride: int,
                        warp: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit rays of the feature pixels of a network input that was warped after its crop and resize.

    Feature pixel ``(j, i)`` has its centre at input pixel ``p = ((j + 0.5)*stride - 0.5, (i + 0.5)*stride - 0.5)``
    of the warped image, which shows pixel ``warp @ (p, 1)`` of the un-warped input; calibkit's crop/resize rule
    (affine per axis) takes that to the raw image, and the camera's own ``unproject`` gives the ray.

    Args:
        camera, image_size, crop, input_size, stride: as :func:`feature_ray_table`.
        warp: ``[3, 3]`` output -> input pixel affine (:func:`fusion.geometry.image_warp.flip_rotate`).

    Returns:
        rays ``[h/stride, w/stride, 3]`` float32 and valid ``[h/stride, w/stride]`` bool; a feature pixel whose centre
        comes from outside the un-warped input (the black corners of a rotation) is invalid.
    """
    from calibkit.raytable import source_pixel_grid

    width, height = input_size
    columns, rows = feature_size(input_size, stride)
    u, v = source_pixel_grid(camera.size, image_size, None if crop is None else tuple(crop), tuple(input_size))
    j, i = np.meshgrid(np.arange(columns), np.arange(rows))
    centres = np.stack([(j + 0.5) * stride - 0.5, (i + 0.5) * stride - 0.5, np.ones(j.shape)], -1)
    q = centres @ np.asarray(warp, dtype=np.float64).T
    inside = (q[..., 0] >= -0.5) & (q[..., 0] <= width - 0.5) & (q[..., 1] >= -0.5) & (q[..., 1] <= height - 0.5)
    source = np.stack([u[0, 0] + q[..., 0] * (u[0, -1] - u[0, 0]) / (width - 1),
                       v[0, 0] + q[..., 1] * (v[-1, 0] - v[0, 0]) / (height - 1)], -1)
    rays, valid = camera.unproject(source)
    return (torch.tensor(np.asarray(rays, dtype=np.float32)),
            torch.tensor(np.asarray(valid, dtype=bool) & inside))


def pinhole_approximation(camera):
    """The pinhole camera that matches ``camera`` at its optical axis (BEVDet's view of a fisheye).

    Focal lengths are the image-plane derivative of the true projection at the axis, measured with the camera's own
    ``project``: ``f_x = du / d(X/Z)`` for a small step of ``X/Z``.
    """
    import calibkit

    step = 1e-4
    points = np.array([[0.0, 0.0, 1.0], [step, 0.0, 1.0], [0.0, step, 1.0]])
    uv, valid = camera.project(points)
    uv = np.asarray(uv, dtype=np.float64)
    if not np.all(np.asarray(valid)):
        raise ValueError("pinhole_approximation: the optical axis does not project into the camera")
    fx = (uv[1, 0] - uv[0, 0]) / step
    fy = (uv[2, 1] - uv[0, 1]) / step
    return calibkit.Pinhole(fx=float(fx), fy=float(fy), cx=float(uv[0, 0]), cy=float(uv[0, 1]), width=camera.width,
                            height=camera.height)


def z_depth_rays(rays: torch.Tensor, valid: torch.Tensor, min_z: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """Rescale unit rays ``(..., 3)`` to ``z = 1`` so that a depth bin means z-depth (pinhole LSS).

    Rays with ``z <= min_z`` cannot be reached by any z-depth and become invalid.
    """
    z = rays[..., 2:3]
    forward = z[..., 0] > min_z
    return rays / z.clamp_min(min_z), valid & forward
