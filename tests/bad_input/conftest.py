"""Bad-input matrices: a tiny KITTI-360 replica and its store, built once per session, and the one-line check every
row of every matrix makes (``tests`` goes on ``sys.path`` for the shared helpers)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

TESTS_DIR = str(Path(__file__).resolve().parents[1])
if TESTS_DIR not in sys.path:
    sys.path.append(TESTS_DIR)

from converters.cli import main as convertkit  # noqa: E402


@pytest.fixture(scope="session")
def tiny_replica(tmp_path_factory) -> Path:
    """A 2-frame, 0.2-scale KITTI-360 replica (one train and one val window)."""
    root = tmp_path_factory.mktemp("bad-input") / "source"
    assert convertkit(["synth", "kitti360", str(root), "--frames", "2", "--scale", "0.2", "--seed", "1",
                       "--quiet"]) == 0
    return root


@pytest.fixture(scope="session")
def tiny_store(tiny_replica, tmp_path_factory) -> Path:
    """The store of :func:`tiny_replica` (images linked, splits ``kitti360_train`` and ``kitti360_val``)."""
    out = tmp_path_factory.mktemp("bad-input") / "store"
    assert convertkit(["kitti360", str(tiny_replica), str(out), "--quiet"]) == 0
    return out
