"""Benchmark: LiDAR–camera extrinsics from 20 noisy 2-D–3-D pairs on KITTI-360's image_02 fisheye, ours against
OpenCV's solvePnP (SQPnP) on the same pairs in the same run.

OpenCV needs perspective-normalised points, so it gets only the pairs in front of the camera (z > 0) while ours
uses every pair, including rays beyond 90°.  Printed: median/max rotation and translation errors over 200 trials
and the time per fit.  Run: ``.venv/bin/python bench/extrinsics.py``.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

import calibkit
from calibkit.extrinsics.correspondences import fit_correspondences
from calibkit.extrinsics.rigid import rotation_angle_deg

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "calibkit"))
from test_calibkit_extrinsics_correspondences import kitti360_camera_from_velodyne, observed_pairs  # noqa: E402


def main(trials: int = 200, pairs: int = 20, noise_px: float = 0.3):
    camera = calibkit.default_rig()["image_02"].camera
    truth = kitti360_camera_from_velodyne("image_02")
    ours, opencv, ours_time, opencv_time = [], [], 0.0, 0.0
    for seed in range(trials):
        points, pixels = observed_pairs(camera, truth, pairs, noise_px, np.random.default_rng(seed))
        bearings, _ = camera.unproject(pixels)
        start = time.perf_counter()
        fit = fit_correspondences(bearings, points)
        ours_time += time.perf_counter() - start
        ours.append((rotation_angle_deg(fit.camera_from_lidar, truth),
                     np.linalg.norm(fit.camera_from_lidar[:3, 3] - truth[:3, 3])))
        front = bearings[:, 2] > 0.05
        normalised = bearings[front, :2] / bearings[front, 2:]
        start = time.perf_counter()
        ok, rvec, tvec = cv2.solvePnP(points[front], normalised, np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
        opencv_time += time.perf_counter() - start
        estimate = np.eye(4)
        estimate[:3, :3], estimate[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        opencv.append((rotation_angle_deg(estimate, truth), np.linalg.norm(estimate[:3, 3] - truth[:3, 3])))
    ours, opencv = np.array(ours), np.array(opencv)
    for name, errors, elapsed in (("ours (all pairs)", ours, ours_time), ("cv2.solvePnP SQPnP (z > 0)", opencv,
                                                                          opencv_time)):
        print(f"{name:28s} rotation median {np.median(errors[:, 0]):.4f} deg max {errors[:, 0].max():.4f} deg; "
              f"translation median {100 * np.median(errors[:, 1]):.3f} cm max {100 * errors[:, 1].max():.3f} cm; "
              f"{1000 * elapsed / trials:.2f} ms per fit")
    print(f"ratio of median translation errors (OpenCV / ours): "
          f"{np.median(opencv[:, 1]) / np.median(ours[:, 1]):.2f}")


if __name__ == "__main__":
    main()
