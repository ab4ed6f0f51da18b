"""Shared fixtures: tiny replicas written once per session through the real CLI (the official KITTI-360 devkit
fixture is project-wide, in ``tests/conftest.py``)."""
from __future__ import annotations

import contextlib
import io

import pytest

from converters.cli import main as convertkit

KITTI360_SEED = 11
KITTI360_FRAMES = 3
KITTI360_SCALE = 0.25


def quiet(function, *args, **kwargs):
    """Call ``function`` with stdout captured (the devkit prints progress)."""
    with contextlib.redirect_stdout(io.StringIO()):
        return function(*args, **kwargs)


@pytest.fixture(scope="session")
def kitti360_replica(tmp_path_factory):
    out = tmp_path_factory.mktemp("kitti360") / "KITTI-360"
    code = convertkit(["synth", "kitti360", str(out), "--frames", str(KITTI360_FRAMES), "--seed", str(KITTI360_SEED),
                       "--scale", str(KITTI360_SCALE), "--quiet"])
    assert code == 0
    return out
