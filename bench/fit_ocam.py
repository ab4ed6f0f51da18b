"""fit-ocam end to end on 20 dual-fisheye 1280x640 board renders (Dur360BEV's 203° lenses).

Prints the detection and optimisation (fit, model-based corner refinement, refits) times, wall-clock and CPU
(the CPU time, of this process and of the worker processes that detect and refine, is the robust figure on a
shared machine), and, per lens, the held-out RMS of our OCam fit against
``cv2.omnidir.calibrate`` on the same corners (2/3 of the views train, weighted as in ``fit-ocam``, 1/3 held out;
each held-out view gets only its pose fitted), with the ratio, the true lens's held-out RMS on the same corners
(the noise floor), the principal-point error with its 1-sigma from the fit's covariance and the largest ray error
up to half the field of view (101.5°; after the best roll about the axis), and the OCam order chosen as
``calibkit fit-ocam`` does without ``--order``.
BLAS runs single-threaded (multi-threaded OpenBLAS spins badly on a shared 2-core machine and then dominates the
optimisation time).  ``--fov DEG`` instead fits one ideal equidistant 640x640 OCam lens of that field of view
(single fisheye; boards drawn by the simulator until ``--views`` lie whole inside the image, only those rendered)
and also reports how well ``invpol`` matches the exact projection over the whole field of view; ``--mei`` runs
``fit-mei`` likewise on renders through KITTI-360's image_02 lens (1400x1400, 0.06 m squares; use ``--views 18``
for 12 training and 6 held-out views).  Usage:
``.venv/bin/python bench/fit_ocam.py [--views 20] [--fov DEG | --mei] [--work DIR]``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.fit.corners import board_points
from calibkit.fit.mei import fit_mei, omnidir_calibrate
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.parallel import shutdown_workers
from calibkit.fit.pipeline import detect_all, fit_lens
from calibkit.fit.pose import held_out_rms
from converters.synth.board import random_board_pose, render_board, write_board_set
from converters.synth.output import write_json, write_png

PATTERN, SQUARE, FOV = (9, 6), 0.04, 203.0
MEI_SQUARE, MEI_FOV = 0.06, 200.0  # KITTI-360 image_02 sees about 200°


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=20)
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--fov", type=float, help="single fisheye: an equidistant 640x640 lens of this FOV (deg)")
    mode.add_argument("--mei", action="store_true", help="fit-mei on renders through KITTI-360's image_02 lens")
    parser.add_argument("--work", type=Path, help="folder for the renders (default: a temporary one)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-fit-ocam-"))
    images = work / "images"
    dual = args.fov is None and not args.mei
    fov = FOV if dual else (MEI_FOV if args.mei else args.fov)
    pattern, square = (PATTERN, MEI_SQUARE) if args.mei else (PATTERN, SQUARE)
    if not (images / "synthetic_ground_truth.json").exists():
        if args.mei:
            lens = calibkit.load_camera(calibkit.rig.kitti360_calibration_dir() / "image_02.yaml")
        else:
            lens = calibkit.OCam.equidistant(640, 640, fov)
        lens.save(work / "lens.json")
        start = time.perf_counter()
        if dual:
            write_board_set(work / "lens.json", images, args.views, pattern, square, seed=7, dual_fisheye=True)
        else:
            write_whole_boards(lens, images, args.views, pattern, square, seed=7)
        print(f"rendered {args.views} views in {time.perf_counter() - start:.1f} s (not timed below)")
    board = board_points(pattern, square)
    files = sorted(images.glob("view_*.png"))
    model = "mei" if args.mei else "ocam"
    start, cpu = time.perf_counter(), time.process_time()
    detections, size = detect_all(files, pattern, dual=dual, fov_deg=fov, progress=False)
    detection_s, detection_cpu = time.perf_counter() - start, time.process_time() - cpu
    start, cpu = time.perf_counter(), time.process_time()
    results = {lens: fit_lens(lens, model, found, board, pattern, size, None, fov)
               for lens, found in detections.items()}
    fit_s, fit_cpu = time.perf_counter() - start, time.process_time() - cpu
    shutdown_workers()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"end to end: {detection_s + fit_s:.1f} s = detection {detection_s:.1f} s + optimisation and corner "
          f"refinement {fit_s:.1f} s ({len(files)} frames of {size[0] * (2 if dual else 1)}x{size[1]}); CPU time "
          f"of the main process {detection_cpu:.1f} s + {fit_cpu:.1f} s, of the worker processes (detection and "
          f"refinement run there) {children.ru_utime + children.ru_stime:.1f} s; load average "
          f"{os.getloadavg()[0]:.2f}")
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
        if args.mei:
            ours = fit_mei(board, train, *size)
        else:
            ours = fit_ocam(board, train, *size, order=result.order, weights=result.weights[:split])
        reference, _, _ = omnidir_calibrate(board, train, *size)
        ours_held = held_out_rms(ours.camera, board, held)
        reference_held = held_out_rms(reference, board, held) if reference is not None else float("nan")
        floor = held_out_rms(truth, board, held)  # the true lens on the same detected corners: the noise floor
        centre, _ = result.camera.project(np.array([0.0, 0.0, 1.0]))
        true_centre, _ = truth.project(np.array([0.0, 0.0, 1.0]))
        std = dict(zip(result.parameter_names, result.parameter_std))
        pp_std = np.hypot(std["xc"], std["yc"]) if "xc" in std else np.hypot(std["u0"], std["v0"])
        order = str(result.order or "-")  # MEI has none
        print(f"{lens:6} {len(pixels):5d} {result.rms_px:10.4f} {ours_held:14.4f} {reference_held:8.4f} "
              f"{ours_held / reference_held:6.3f} {floor:9.4f} {ours_held / floor:9.3f} "
              f"{np.linalg.norm(centre - true_centre):9.3f} {pp_std:6.3f} "
              f"{max_ray_error_deg(truth, result.camera, fov):11.4f} {order:>5}")
        if model == "ocam":
            print(f"{lens:6} invpol: {invpol_report(result.camera, fov)}")


def write_whole_boards(camera, out: Path, views: int, pattern, square, seed: int) -> None:
    """``views`` simulator board renders (``view_%03d.png``) of boards lying whole at least 5 px inside the image
    (poses drawn as ``calibkit synth-board`` does), with their true corners in ``synthetic_ground_truth.json``."""
    table = calibkit.ray_table(camera)
    coarse = calibkit.ray_table(camera, resize=(350, 350))  # pose sampling only
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xB0A2D]))
    board, records = board_points(pattern, square), []
    while len(records) < views:
        pose = random_board_pose(camera, coarse, pattern, square, rng)
        uv, valid = camera.project(board @ pose[:3, :3].T + pose[:3, 3])
        if not (valid.all() and np.all((uv > 5) & (uv < np.array(camera.size) - 5))):
            continue
        view = render_board(camera, pose, pattern, square, rng, table)
        name = f"view_{len(records):03d}.png"
        write_png(out / name, np.repeat(view.image[..., None], 3, -1))
        records.append({"file": name, "camera_from_board": view.camera_from_board.tolist(),
                        "corners": view.corners.tolist()})
    write_json(out / "synthetic_ground_truth.json", {"camera": camera.to_dict(), "views": records})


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


def invpol_report(camera, fov_deg) -> str:
    """Coverage, monotonicity and largest deviation of ``invpol`` from the exact projection up to fov/2."""
    angles = np.radians(np.linspace(0, fov_deg / 2, 400))
    rays = np.stack([np.sin(angles), np.zeros_like(angles), np.cos(angles)], 1)
    exact, valid = camera.project(rays)
    fast, _ = camera.project_invpol(rays)
    rho = np.polynomial.polynomial.polyval(angles - np.pi / 2, camera.invpol)  # OCam's theta = angle - 90°
    return (f"{len(camera.invpol)} coefficients, exact projection valid to {np.degrees(camera.theta_max):.2f}°, "
            f"max |invpol - exact| {np.nanmax(np.abs(fast - exact)[valid]):.4f} px up to "
            f"{np.degrees(angles[valid][-1]):.1f}°, monotonic: {bool(np.all(np.diff(rho) > 0))}")


if __name__ == "__main__":
    main()
