"""Targetless extrinsics on a 20-frame KITTI-360 replica: time and error from starts 2 deg / 10 cm off.

    python bench/extrinsics_targetless.py [--replica DIR] [--starts 4] [--mi 1]

Without ``--replica`` a half-scale 20-frame replica is simulated into a temporary folder first (not timed).  Each
start turns both fisheyes (image_02, image_03) by exactly 2 deg about a random axis and shifts them by exactly
10 cm; the rig is refined together and the errors against the replica's calibration are printed next to the start
error, with the reported std, the largest per-axis |error| / std (``z max``: rotation about the camera axes and
translation, so an honest std keeps it within ~3) and the wall and CPU time of the whole rig fit (both cameras,
reading the files and the jackknife for the std included).  ``--mi N``
also runs the mutual-information objective from the first N starts.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "calibkit"))
from test_calibkit_extrinsics_targetless import (SEQUENCE, error_vector, errors, perturbed,  # noqa: E402
                                                 request_for, truth)

from calibkit.extrinsics import targetless  # noqa: E402
from converters.cli import main as convertkit  # noqa: E402

CAMERAS = ("image_02", "image_03")


def run(replica: Path, starts: int, mi_starts: int) -> None:
    references = [truth(replica, name) for name in CAMERAS]
    frames = len(list((replica / "data_3d_raw" / SEQUENCE / "velodyne_points" / "data").iterdir()))
    print(f"replica {replica} ({frames} frames); target <= 0.3 deg, <= 3 cm, <= 60 s")
    print(f"{'objective':9} {'start':>5} {'camera':8} {'start deg':>9} {'start cm':>8} {'deg':>6} {'cm':>6} "
          f"{'std deg':>7} {'std cm':>6} {'z max':>5} {'time s':>6} {'cpu s':>6}  notes")
    for objective, count in (("edges", starts), ("mi", mi_starts)):
        for seed in range(count):
            rng = np.random.default_rng(100 + seed)
            initial = [perturbed(reference, rng) for reference in references]
            began, began_cpu = time.perf_counter(), time.process_time()
            results = targetless.solve(request_for(replica, CAMERAS, initial, objective=objective))
            elapsed, cpu = time.perf_counter() - began, time.process_time() - began_cpu
            for name, result, reference, start in zip(CAMERAS, results, references, initial):
                start_deg, start_m = errors(start, reference)
                deg, metres = errors(result.camera_from_lidar, reference)
                std = np.r_[result.rotation_std_deg, result.translation_std_m]
                z_max = np.max(np.abs(error_vector(result.camera_from_lidar, reference)) / std)
                print(f"{objective:9} {seed:5d} {name:8} {start_deg:9.2f} {100 * start_m:8.1f} {deg:6.3f} "
                      f"{100 * metres:6.2f} {result.rotation_std_deg.max():7.3f} "
                      f"{100 * result.translation_std_m.max():6.2f} {z_max:5.1f} {elapsed:6.1f} {cpu:6.1f}  "
                      f"{'; '.join(result.notes)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replica", type=Path, help="an existing KITTI-360 replica (default: simulate one)")
    parser.add_argument("--starts", type=int, default=4)
    parser.add_argument("--mi", type=int, default=1, help="starts also run with the MI objective")
    args = parser.parse_args()
    if args.replica:
        run(args.replica, args.starts, args.mi)
        return
    with tempfile.TemporaryDirectory() as folder:
        replica = Path(folder) / "kitti360"
        convertkit(["synth", "kitti360", str(replica), "--frames", "20", "--seed", "0", "--scale", "0.5", "--quiet"])
        run(replica, args.starts, args.mi)


if __name__ == "__main__":
    main()
