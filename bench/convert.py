"""Benchmark: conversion frames per second of each converter with 1 and 2 workers against the I/O floor.

For each dataset a replica is simulated once (``--frames`` frames at ``--scale``, native size by default: the work per
frame and the floor both grow with the scan size, the fixed cost of a run does not); ``--replicas DIR`` keeps the
replicas for later runs. The floor is reading every source scan and writing it back to a scratch folder. The floor
and the 1- and 2-worker conversions are measured ``--repeats`` times, interleaved and each after a sync so that all
meet the same page-cache state, and the fastest of each counts: with the source in the page cache (warm) and, with
``--cold``, read from disk after dropping the cache (a whole dataset does not fit in memory). Printed per
converter: frames/s with 1 and 2 workers, time / floor time (target <= 2), the 2-worker speed-up (target near 2,
bounded by the machine's own 2-process scaling, measured first; workers take runs of a scene's frames, so it does
not depend on the number of scenes) and the CPU seconds of each run (this process and its workers: equal CPU means
no parallel overhead, whatever the machine's load). KITTI-360 and Fisheye3DOD images are linked; Dur360BEV's
hemispheres must be decoded from the dual-fisheye frame and encoded, so its warm line adds a second floor that also
does that (read and decode every frame PNG, encode and write its two hemisphere PNGs) and the time against it.
Run: ``.venv/bin/python bench/convert.py [--frames 100] [--scale 1] [--replicas DIR] [--repeats 3] [--cold]
[--datasets kitti360 ...]``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import resource
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2

from calibkit.dur360bev_rig import upright_halves
from converters.cli import main as convertkit

SCANS = {"kitti360": "data_3d_raw/*/velodyne_points/data/*.bin", "fisheye3dod": "*/*/lidar/*.bin",
         "dur360bev": "ouster_points/data/*.bin"}
DROP_CACHES = Path("/proc/sys/vm/drop_caches")
DERIVED_IMAGES = {"dur360bev": "image/data/*.png"}    # dual-fisheye frames whose hemispheres are written


def spin(count: int) -> int:
    total = 0
    for value in range(count):
        total += value
    return total


def machine_scaling(count: int = 4_000_000) -> float:
    """Speed-up of two processes over one on a pure-Python loop: what 2 workers can gain on this machine."""
    start = time.perf_counter()
    spin(count)
    spin(count)
    serial = time.perf_counter() - start
    with ProcessPoolExecutor(2) as pool:
        start = time.perf_counter()
        list(pool.map(spin, [count, count]))
        parallel = time.perf_counter() - start
    return serial / parallel


def io_floor(replica: Path, pattern: str, scratch: Path) -> float:
    """Seconds to read every scan of the replica and write it to ``scratch``."""
    scratch.mkdir()
    start = time.perf_counter()
    for index, path in enumerate(sorted(replica.glob(pattern))):
        (scratch / f"{index}.bin").write_bytes(path.read_bytes())
    return time.perf_counter() - start


def hemispheres_floor(replica: Path, pattern: str, scratch: Path) -> float:
    """Seconds to read and decode every dual-fisheye frame and write its two hemispheres as PNG to ``scratch``."""
    scratch.mkdir()
    start = time.perf_counter()
    for index, path in enumerate(sorted(replica.glob(pattern))):
        for channel, image in upright_halves(cv2.imread(str(path), cv2.IMREAD_COLOR)).items():
            (scratch / f"{index}-{channel}.png").write_bytes(cv2.imencode(".png", image)[1].tobytes())
    return time.perf_counter() - start


def measured(step, scratch: Path, cold: bool):
    """``step()`` after ``os.sync()`` (and, when ``cold``, after dropping the page cache, as when a dataset larger
    than the memory is read from disk); the ``scratch`` folder it writes is removed afterwards."""
    os.sync()
    if cold:
        DROP_CACHES.write_text("1\n")
    result = step()
    shutil.rmtree(scratch)
    return result


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished children (the workers)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def timed_conversion(dataset: str, replica: Path, out: Path, workers: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one conversion (which reads its source afresh, as a new process does, since
    the converters forget their caches with every run; its summary is not printed)."""
    start, cpu = time.perf_counter(), cpu_seconds()
    with contextlib.redirect_stdout(io.StringIO()):
        assert convertkit([dataset, str(replica), str(out), "--quiet", "--workers", str(workers)]) == 0
    return time.perf_counter() - start, cpu_seconds() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--replicas", type=Path, help="folder keeping the replicas between runs")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved measurements; the fastest of each counts")
    parser.add_argument("--cold", action="store_true", help="also measure with the page cache dropped before each "
                        "measurement (needs write access to /proc/sys/vm/drop_caches)")
    parser.add_argument("--datasets", nargs="+", choices=list(SCANS), default=list(SCANS), help="default: all three")
    args = parser.parse_args()
    if args.cold and not os.access(DROP_CACHES, os.W_OK):
        parser.error(f"--cold needs write access to {DROP_CACHES}")
    print(f"machine: 2 processes run a pure-Python loop {machine_scaling():.2f}x faster than 1 (the bound on the "
          "2-worker speed-up below)")
    with tempfile.TemporaryDirectory(prefix="bench-convert-") as folder:
        root = Path(folder)
        for dataset in args.datasets:
            pattern = SCANS[dataset]
            replica = (args.replicas or root) / f"{dataset}-{args.frames}-{args.scale:g}"
            if not (replica / "synthetic_ground_truth.json").is_file():
                shutil.rmtree(replica, ignore_errors=True)
                assert convertkit(["synth", dataset, str(replica), "--frames", str(args.frames), "--seed", "11",
                                   "--scale", str(args.scale), "--quiet"]) == 0
            frames = len(list(replica.glob(pattern)))
            timed_conversion(dataset, replica, root / "warm", 1)   # imports, numba's cache and the page cache
            shutil.rmtree(root / "warm")
            images = None
            if dataset in DERIVED_IMAGES:
                images = min(hemispheres_floor(replica, DERIVED_IMAGES[dataset], root / f"images{k}")
                             for k in range(3))
            for cold in ([False, True] if args.cold else [False]):
                floors, runs = [], {1: [], 2: []}
                for repeat in range(args.repeats):    # interleaved, each after a sync: the same page-cache state
                    floors.append(measured(lambda: io_floor(replica, pattern, root / "floor"), root / "floor", cold))
                    for workers, times in runs.items():
                        times.append(measured(lambda: timed_conversion(dataset, replica, root / "out", workers),
                                              root / "out", cold))
                floor = min(floors)
                (one, one_cpu), (two, two_cpu) = (min(times) for times in runs.values())
                line = (f"{dataset:12s} {frames} frames, {'cold' if cold else 'warm'} cache: 1 worker "
                        f"{frames / one:6.1f} frames/s ({one / floor:4.1f}x the I/O floor of {frames / floor:6.1f}")
                if images is not None and not cold:
                    line += f"; {one / (floor + images):4.2f}x the floor with hemisphere PNGs of " \
                            f"{frames / (floor + images):5.1f}"
                print(f"{line}), 2 workers {frames / two:6.1f} frames/s (speed-up {one / two:4.2f}); "
                      f"CPU {one_cpu:.2f} s / {two_cpu:.2f} s")
            for path in root.glob("images*"):
                shutil.rmtree(path)


if __name__ == "__main__":
    main()
