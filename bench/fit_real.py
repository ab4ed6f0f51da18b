"""fit-ocam --dual-fisheye end to end on real photographs: Ricoh Theta S lens images rebuilt into raw dual frames.

Takes a folder with ``front/`` and ``back/`` upright single-lens PNGs (the Theta S set described in
docs/cameras.md §4.5: 640x640 each, 8x5 inner corners, 30 mm squares), writes ``--frames`` raw 1280x640 frames
``hconcat(rot90ccw(front), rot90cw(back))`` into a work folder (frame k pairs front image k mod F with back image
(3k + k div F) mod B, so with more frames than images the halves repeat in new pairs; each still costs a detection), and
runs ``calibkit.fit.pipeline.run`` on them, printing wall-clock time with the load average and the CPU time of
the main and worker processes (the robust figure on a shared machine). For each lens
it also counts the halves on which OpenCV's own detectors find the board (``cv2.findChessboardCornersSB`` with
``CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY``, and ``cv2.findChessboardCorners`` with adaptive threshold and
normalisation), the reference for "views used", and compares the held-out RMS of our OCam fit with
``cv2.omnidir.calibrate`` on the same refined corners (even views train, odd views held out, only their poses
fitted; ``held_out_rms`` over the corners ``fit-ocam`` kept).  The front/back halves were recorded separately, so
``rig.json`` must refuse a lens-to-lens pose.
Usage: ``.venv/bin/python bench/fit_real.py THETA_DIR [--frames 20] [--work DIR] [--order N] [--skip-opencv]``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import resource
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from calibkit.fit.corners import board_points
from calibkit.fit.mei import omnidir_calibrate
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.order import held_out_rms
from calibkit.fit.parallel import shutdown_workers
from calibkit.fit.pipeline import run

PATTERN, SQUARE, FOV = (8, 5), 0.03, 200.0


def write_dual_frames(source: Path, out: Path, frames: int) -> list[Path]:
    """``frames`` raw dual frames (H, 2H) built from ``source``/front and ``source``/back, as PNGs in ``out``."""
    fronts, backs = sorted((source / "front").glob("*.png")), sorted((source / "back").glob("*.png"))
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for k in range(frames):
        path = out / f"dual_{k:03d}.png"
        if not path.exists():
            front = cv2.imread(str(fronts[k % len(fronts)]))
            back = cv2.imread(str(backs[(3 * k + k // len(fronts)) % len(backs)]))
            frame = np.hstack([cv2.rotate(front, cv2.ROTATE_90_COUNTERCLOCKWISE),
                               cv2.rotate(back, cv2.ROTATE_90_CLOCKWISE)])
            cv2.imwrite(str(path), frame)
        written.append(path)
    return written


def opencv_counts(folder: Path) -> tuple[int, int, int]:
    """(SB exhaustive, classic, either) counts of images in ``folder`` where OpenCV finds the whole board."""
    sb = classic = either = 0
    for path in sorted(folder.glob("*.png")):
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        found_sb = cv2.findChessboardCornersSB(grey, PATTERN, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)[0]
        found_classic = cv2.findChessboardCorners(
            grey, PATTERN, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)[0]
        sb, classic, either = sb + found_sb, classic + found_classic, either + (found_sb or found_classic)
    return sb, classic, either


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="folder with front/ and back/ single-lens images")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--work", type=Path, help="folder for the dual frames and outputs (default: temporary)")
    parser.add_argument("--order", type=int, help="OCam order (default: chosen automatically)")
    parser.add_argument("--skip-opencv", action="store_true", help="do not count OpenCV's detections")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-fit-real-"))
    files = write_dual_frames(args.source, work / f"frames{args.frames}", args.frames)
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    start, cpu = time.perf_counter(), time.process_time()
    results = run(files, PATTERN, SQUARE, dual=True, fov_deg=FOV, order=args.order, out=work / "calibration")
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    shutdown_workers()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    workers = children.ru_utime + children.ru_stime
    print(f"end to end: {wall:.1f} s for {len(files)} dual frames; CPU {cpu:.1f} s main process + {workers:.1f} s "
          f"worker processes = {cpu + workers:.1f} s ({(cpu + workers) / 2:.1f} s on 2 idle cores at best); load "
          f"average after: {os.getloadavg()[0]:.2f}")
    board = board_points(PATTERN, SQUARE)
    for result in results:
        print(f"{result.name}: {len(result.files)} views used, RMS {result.rms_px:.4f} px, order {result.order}; "
              f"removed: {[f'{f.name}: {r}' for f, r in result.dropped]}; notes: {result.notes}")
        train, held = np.arange(0, len(result.pixels), 2), np.arange(1, len(result.pixels), 2)
        ours = fit_ocam(board, result.pixels[train], 640, 640, order=result.order, weights=result.weights[train])
        reference, _, _ = omnidir_calibrate(board, result.pixels[train], 640, 640)
        kept = result.kept[held]
        scores = [held_out_rms(camera, board, result.pixels[held], kept) if camera is not None else (np.nan, 1)
                  for camera in (ours.camera, reference)]
        ours_rms, omnidir_rms = (float(np.sqrt(total / count)) for total, count in scores)
        print(f"{result.name}: held-out RMS ours {ours_rms:.4f} px, cv2.omnidir {omnidir_rms:.4f} px "
              f"(ratio {ours_rms / omnidir_rms:.3f}; {len(train)} training, {len(held)} held-out views)")
    print("rig:", (work / "calibration" / "rig.json").read_text().split('"source": ')[1].split("\n")[0])
    if not args.skip_opencv:
        for lens in ("front", "back"):
            sb, classic, either = opencv_counts(args.source / lens)
            count = len(list((args.source / lens).glob("*.png")))
            print(f"OpenCV on the {count} {lens} images: SB exhaustive {sb}, classic {classic}, either {either}")


if __name__ == "__main__":
    main()
