"""Shared fixtures: tiny replicas written once per session through the real CLI, and the official KITTI-360
devkit made importable on numpy 2 / PyYAML 6 / matplotlib 3.9+ (the shims the dataset spec prescribes)."""
from __future__ import annotations

import contextlib
import io

import matplotlib
import matplotlib.cm
import numpy as np
import pytest
import yaml

from converters.cli import main as convertkit

KITTI360_SEED = 11
KITTI360_FRAMES = 3
KITTI360_SCALE = 0.25


@pytest.fixture(scope="session")
def kitti360scripts():
    """The official devkit modules, with np.int, yaml.load(Loader=...) and cm.get_cmap restored."""
    if not hasattr(np, "int"):
        np.int = int
    if not hasattr(matplotlib.cm, "get_cmap"):
        matplotlib.cm.get_cmap = matplotlib.colormaps.get_cmap
    original_load = yaml.load
    yaml.load = lambda stream, Loader=yaml.SafeLoader: original_load(stream, Loader=Loader)
    from kitti360scripts.helpers import annotation, labels, project
    from kitti360scripts.viewer import kitti360Viewer3DRaw
    yield type("Devkit", (), {"annotation": annotation, "labels": labels, "project": project,
                              "viewer": kitti360Viewer3DRaw})
    yaml.load = original_load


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
