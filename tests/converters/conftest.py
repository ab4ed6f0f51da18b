"""Converter test set-up: ``devkit_oracle`` importable, and replicas and stores built once per session."""
import sys
from pathlib import Path

import pytest

from converters.cli import main as convertkit

TESTS_DIR = str(Path(__file__).resolve().parents[1])
if TESTS_DIR not in sys.path:
    sys.path.append(TESTS_DIR)

KITTI360_FRAMES = 4


@pytest.fixture(scope="session")
def kitti360_replica(tmp_path_factory) -> Path:
    """A 4-frame quarter-scale KITTI-360 replica (two annotation windows: train 0-1, val 2-3)."""
    root = tmp_path_factory.mktemp("replica") / "kitti360"
    assert convertkit(["synth", "kitti360", str(root), "--frames", str(KITTI360_FRAMES), "--seed", "5",
                       "--scale", "0.25", "--quiet"]) == 0
    return root


@pytest.fixture(scope="session")
def kitti360_store(kitti360_replica, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("store") / "kitti360"
    assert convertkit(["kitti360", str(kitti360_replica), str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def fisheye3dod_replica(tmp_path_factory) -> Path:
    """A 4-key-frame quarter-scale Fisheye3DOD replica (3 train + 1 val key frames of one CARLA scene)."""
    root = tmp_path_factory.mktemp("replica") / "fisheye3dod"
    assert convertkit(["synth", "fisheye3dod", str(root), "--frames", "4", "--seed", "2", "--scale", "0.25",
                       "--quiet"]) == 0
    return root


@pytest.fixture(scope="session")
def fisheye3dod_store(fisheye3dod_replica, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("store") / "fisheye3dod"
    assert convertkit(["fisheye3dod", str(fisheye3dod_replica), str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="session")
def dur360bev_replica(tmp_path_factory) -> Path:
    """A 4-frame quarter-scale Dur360BEV replica (train 0, 1, 3; test 2)."""
    root = tmp_path_factory.mktemp("replica") / "dur360bev"
    assert convertkit(["synth", "dur360bev", str(root), "--frames", "4", "--seed", "2", "--scale", "0.25",
                       "--quiet"]) == 0
    return root


@pytest.fixture(scope="session")
def dur360bev_store(dur360bev_replica, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("store") / "dur360bev"
    assert convertkit(["dur360bev", str(dur360bev_replica), str(out), "--quiet"]) == 0
    return out
