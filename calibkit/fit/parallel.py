"""Per-image work spread over processes, in order, with a progress bar.

The worker processes are started with ``spawn`` (a forked child inherits OpenCV's and OpenBLAS's thread pools in
a broken state and can deadlock in its first call), with single-threaded BLAS and OpenCV (one process per core
already fills the machine; more threads only spin), and kept for the life of the program, so that each phase of a
calibration does not pay their start-up (importing calibkit) again.  As with any ``spawn`` pool, a script that
calls this code must guard its own work with ``if __name__ == "__main__":`` (the workers import the script), or
pass ``workers=1``.
"""
from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import cv2
from tqdm import tqdm

_POOLS: dict[int, ProcessPoolExecutor] = {}


SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}  # read by BLAS when a process loads it


def _single_threaded() -> None:
    cv2.setNumThreads(1)


@contextlib.contextmanager
def _child_environment():
    """``SINGLE_THREADED`` in the environment while worker processes are started (they copy it), then restored."""
    previous = {name: os.environ.get(name) for name in SINGLE_THREADED}
    os.environ.update(SINGLE_THREADED)
    try:
        yield
    finally:
        for name, value in previous.items():
            if value is None:
                os.environ.pop(name)
            else:
                os.environ[name] = value


def default_workers() -> int:
    """One worker process per core this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _pool(workers: int) -> ProcessPoolExecutor:
    if workers not in _POOLS:
        _POOLS[workers] = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                              initializer=_single_threaded)
    return _POOLS[workers]


@atexit.register
def shutdown_workers() -> None:
    """Stop the worker processes (a later call starts new ones); their CPU time then counts as the caller's
    children's (``resource.getrusage(RUSAGE_CHILDREN)``)."""
    for pool in _POOLS.values():
        pool.shutdown(cancel_futures=True)
    _POOLS.clear()


def parallel_map(function, items: list, desc: str, progress: bool = True, workers: int | None = None) -> list:
    """``[function(item) for item in items]`` computed in ``workers`` processes (default: one per core; 1 runs in
    this process), shown as a tqdm bar named ``desc``.  ``function`` and the items must pickle."""
    workers = min(workers or default_workers(), len(items))
    bar = dict(desc=desc, total=len(items), disable=None if progress else True)  # None: off unless a terminal
    if workers <= 1:
        return [function(item) for item in tqdm(items, **bar)]
    with _child_environment():  # map submits every item now, starting the workers still missing
        results = _pool(workers).map(function, items)
    return list(tqdm(results, **bar))
