"""Benchmark: building the 1400x1400 KITTI-360 image_02 ray table against cv2.omnidir.undistortPoints.

Both unproject every pixel of the image with the full MEI model (k1, k2, p1, p2) in the same run; the ratio is
omnidir time / our time.  Agreement is measured where omnidir is right (rays in front of the camera); behind the
sensor plane omnidir returns x/z and so loses the sign of z.  Run: ``.venv/bin/python bench/cameras.py``.
"""
from __future__ import annotations

import time

import cv2
import numpy as np

import calibkit
from calibkit.raytable import compute_ray_table, source_pixel_grid


def best_of(repeats, function):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def main():
    camera = calibkit.load_camera(calibkit.rig.kitti360_calibration_dir() / "image_02.yaml")  # full model
    radial = camera.replace(tangential=False)
    compute_ray_table(camera, resize=(16, 16))  # warm the lazily built inversion tables
    compute_ray_table(radial, resize=(16, 16))
    ours_time, (rays, valid) = best_of(3, lambda: compute_ray_table(camera, dtype=np.float64))
    radial_time, _ = best_of(3, lambda: compute_ray_table(radial))

    u, v = source_pixel_grid(camera.size)
    pixels = np.stack([u, v], axis=-1).reshape(1, -1, 2).astype(np.float64)
    K = np.array([[camera.gamma1, camera.gamma1 * camera.skew, camera.u0], [0, camera.gamma2, camera.v0], [0, 0, 1]])
    D = np.array([[camera.k1, camera.k2, camera.p1, camera.p2]])
    omnidir_time, normalised = best_of(3, lambda: cv2.omnidir.undistortPoints(pixels, K, D, np.array([camera.xi]),
                                                                                np.eye(3)))
    normalised = normalised.reshape(camera.height, camera.width, 2)
    omnidir_rays = np.concatenate([normalised, np.ones_like(normalised[..., :1])], axis=-1)
    omnidir_rays /= np.linalg.norm(omnidir_rays, axis=-1, keepdims=True)

    front = valid & (rays[..., 2] > 1e-3)
    behind = valid & (rays[..., 2] < -1e-3)
    cross = np.linalg.norm(np.cross(rays[front], omnidir_rays[front]), axis=-1)
    angle = np.degrees(np.arctan2(cross, np.sum(rays[front] * omnidir_rays[front], axis=-1)))
    flipped = np.mean(np.sum(rays[behind] * omnidir_rays[behind], axis=-1) < 0)

    print(f"image_02 1400x1400 ray table, full MEI (k1,k2,p1,p2): ours {ours_time:.3f} s, "
          f"cv2.omnidir.undistortPoints {omnidir_time:.3f} s, ratio {omnidir_time / ours_time:.2f}x")
    print(f"image_02 1400x1400 ray table, radial-only MEI (KITTI-360/GA-HF), float32: ours {radial_time:.3f} s, "
          f"ratio vs omnidir {omnidir_time / radial_time:.2f}x")
    print(f"agreement in front of the camera ({front.sum()} px): max {angle.max():.2e} deg")
    print(f"rays beyond 90 deg: {behind.sum()} px; omnidir points {100 * flipped:.1f} % of them the wrong way")


if __name__ == "__main__":
    main()
