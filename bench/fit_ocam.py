"""fit-ocam end to end on 20 dual-fisheye 1280x640 board renders (Dur360BEV's 203° lenses).

Prints the detection and optimisation (fit, model-based corner refinement, refits) times, wall-clock and CPU
(the CPU time is the robust figure on a shared machine), and, per lens, the held-out RMS of our OCam fit against
``cv2.omnidir.calibrate`` on the same corners (2/3 of the views train, 1/3 held out; each held-out view gets only
its pose fitted), with the ratio, the true lens's held-out RMS on the same corners (the noise floor), the
principal-point error with its 1-sigma from the fit's covariance and the largest ray error up to 101.5° (after
the best roll about the axis), and the OCam order chosen as ``calibkit fit-ocam`` does without ``--order``.
BLAS runs single-threaded (multi-threaded OpenBLAS spins badly on a shared 2-core machine and then dominates the
optimisation time).  Usage: ``.venv/bin/python bench/fit_ocam.py [--views 20]
[--work DIR]``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.fit.corners import board_points
from calibkit.fit.mei import omnidir_calibrate
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.pipeline import detect_all, fit_lens
from calibkit.fit.pose import held_out_rms
from converters.synth.board import write_board_set

PATTERN, SQUARE, FOV = (9, 6), 0.04, 203.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=20)
    parser.add_argument("--work", type=Path, help="folder for the renders (default: a temporary one)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-fit-ocam-"))
    images = work / "images"
    if not (images / "synthetic_ground_truth.json").exists():
        lens = calibkit.OCam.equidistant(640, 640, FOV)
        lens.save(work / "lens.json")
        start = time.perf_counter()
        write_board_set(work / "lens.json", images, args.views, PATTERN, SQUARE, seed=7, dual_fisheye=True)
        print(f"rendered {args.views} dual-fisheye views in {time.perf_counter() - start:.1f} s (not timed below)")
    board = board_points(PATTERN, SQUARE)
    files = sorted(images.glob("view_*.png"))
    start, cpu = time.perf_counter(), time.process_time()
    detections, size = detect_all(files, PATTERN, dual=True, fov_deg=FOV, progress=False)
    detection_s, detection_cpu = time.perf_counter() - start, time.process_time() - cpu
    start, cpu = time.perf_counter(), time.process_time()
    results = {lens: fit_lens(lens, "ocam", found, board, PATTERN, size, None, FOV)
               for lens, found in detections.items()}
    fit_s, fit_cpu = time.perf_counter() - start, time.process_time() - cpu
    print(f"end to end: {detection_s + fit_s:.1f} s = detection {detection_s:.1f} s + optimisation and corner "
          f"refinement {fit_s:.1f} s ({len(files)} frames of 1280x640, target <= 30 s); CPU time "
          f"{detection_cpu:.1f} s + {fit_cpu:.1f} s")
    truth = calibkit.load_camera(work / "lens.json")
    print(f"{'lens':6} {'views':>5} {'train RMS':>10} {'held-out ours':>14} {'omnidir':>8} {'ratio':>6} "
          f"{'true lens':>9} {'ours/true':>9} {'pp err px':>9} {'pp std':>6} {'ray err deg':>11} {'order':>5}")
    for lens, result in results.items():
        pixels = result.pixels
        split = max(3, int(round(len(pixels) * 2 / 3)))
        train, held = pixels[:split], pixels[split:]
        if len(held) == 0:
            print(f"{lens:6} {len(pixels):5d} too few views for a held-out split")
            continue
        ours = fit_ocam(board, train, *size, order=result.order)
        reference, _, _ = omnidir_calibrate(board, train, *size)
        ours_held = held_out_rms(ours.camera, board, held)
        reference_held = held_out_rms(reference, board, held) if reference is not None else float("nan")
        floor = held_out_rms(truth, board, held)  # the true lens on the same detected corners: the noise floor
        centre, _ = result.camera.project(np.array([0.0, 0.0, 1.0]))
        true_centre, _ = truth.project(np.array([0.0, 0.0, 1.0]))
        std = dict(zip(result.parameter_names, result.parameter_std))
        print(f"{lens:6} {len(pixels):5d} {result.rms_px:10.4f} {ours_held:14.4f} {reference_held:8.4f} "
              f"{ours_held / reference_held:6.3f} {floor:9.4f} {ours_held / floor:9.3f} "
              f"{np.linalg.norm(centre - true_centre):9.3f} {np.hypot(std['xc'], std['yc']):6.3f} "
              f"{max_ray_error_deg(truth, result.camera, FOV):11.4f} {result.order:5d}")


def max_ray_error_deg(truth, fitted, fov_deg) -> float:
    """Largest angle between true and fitted rays of the same pixels up to fov/2, after the best roll."""
    angles = np.radians(np.linspace(0, fov_deg / 2, 40))
    rays = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)]
                     for a in angles for b in np.linspace(-np.pi, np.pi, 24, endpoint=False)])
    back, _ = fitted.unproject(truth.project(rays)[0])

    def errors(roll):
        rolled = back @ Rotation.from_rotvec([0, 0, roll]).as_matrix().T
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(rolled, rays), axis=1), np.sum(rolled * rays, 1)))

    roll = minimize_scalar(lambda r: np.mean(errors(r) ** 2), bounds=(-0.05, 0.05), method="bounded").x
    return float(np.max(errors(roll)))


if __name__ == "__main__":
    main()
