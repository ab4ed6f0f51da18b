"""Benchmark: board-based LiDAR–camera extrinsics (``fit-extrinsics --method board``) on 20 simulated board poses
(converters.synth.lidar_board: 800x800 190-deg equidistant OCam lens, HDL-64E-like scan, 1.5 cm range noise).

Printed: the time of the whole fit (corner detection, board planes by RANSAC, start, joint least squares) split
into observation and fit, the rotation/translation error of the joint fit, and in the same run the closed-form
plane-only start (normals by Kabsch, offsets by least squares) on the same boards as the reference.
Run: ``.venv/bin/python bench/extrinsics_board.py [POSES]`` (the scene is written to a temporary folder).
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import calibkit
from calibkit.extrinsics.board import fit_observed, observe, start
from calibkit.extrinsics.commands import parse_init
from calibkit.extrinsics.frames import pair_frames
from calibkit.extrinsics.problem import CameraInput, ExtrinsicRequest
from calibkit.extrinsics.rigid import rotation_angle_deg
from converters.synth.lidar_board import DEFAULT_CAMERA_POSE, write_lidar_board_set

PATTERN, SQUARE = (7, 5), 0.1


def _errors(fitted, truth):
    return rotation_angle_deg(fitted, truth), 100 * float(np.linalg.norm(fitted[:3, 3] - truth[:3, 3]))


def main(poses: int = 20, seed: int = 0) -> None:
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        calibkit.save_camera(calibkit.OCam.equidistant(800, 800, 190.0, order=6), folder / "lens.json")
        write_lidar_board_set([folder / "lens.json"], folder / "set", poses, PATTERN, SQUARE, seed,
                              [parse_init(DEFAULT_CAMERA_POSE)])
        scene = folder / "set"
        truth = np.array(json.loads((scene / "synthetic_ground_truth.json").read_text())["camera_from_lidar"])
        camera = CameraInput("camera", str(scene / "camera.json"), calibkit.load_camera(scene / "camera.json"))
        request = ExtrinsicRequest((camera,), tuple(pair_frames([scene / "lidar"], [[scene / "image"]])), (),
                                   PATTERN, SQUARE)
        began, began_cpu = time.perf_counter(), time.process_time()
        planes, views = observe(request)
        observed = time.perf_counter()
        result = fit_observed(request, planes, views)[0]
        finished, cpu = time.perf_counter(), time.process_time() - began_cpu
        used = [f for f in range(poses) if not isinstance(planes[f], str) and not isinstance(views[f][0], str)]
        closed_form = start(camera, [planes[f] for f in used], [views[f][0] for f in used])
    print(f"board fit, {poses} poses ({len(used)} usable): {finished - began:.2f} s "
          f"(observation {observed - began:.2f} s, start + joint fit {finished - observed:.2f} s; CPU time of this "
          f"process, all threads: {cpu:.2f} s)")
    for name, transform in (("plane-only closed form (reference)", closed_form),
                            ("joint corners + point-to-plane fit", result.camera_from_lidar)):
        rotation, translation = _errors(transform, truth)
        print(f"  {name:36s} rotation error {rotation:.4f} deg, translation error {translation:.3f} cm")
    print(f"  reported std: rotation {np.round(result.rotation_std_deg, 4).tolist()} deg, translation "
          f"{np.round(100 * np.asarray(result.translation_std_m), 3).tolist()} cm")
    plane_rms = [frame["plane_rms_mm"] for frame in result.per_frame]
    print(f"  per-frame plane RMS (LiDAR returns vs the camera's board plane) {min(plane_rms):.1f}-"
          f"{max(plane_rms):.1f} mm")


if __name__ == "__main__":
    main(*(int(value) for value in sys.argv[1:2]))
