"""Project-wide test set-up: the shared reference data folder, an isolated ray-table cache and the official KITTI-360
devkit made importable on numpy 2 / PyYAML 6 / matplotlib 3.9+ (the shims the dataset spec prescribes)."""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import matplotlib.cm
import numpy as np
import pytest
import yaml

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = Path(os.environ.get("GAHF_SHARED_DIR", REPO_ROOT.parent / "shared"))


@pytest.fixture(scope="session", autouse=True)
def _isolated_ray_table_cache(tmp_path_factory):
    """Keep ray tables written by tests out of the user's cache."""
    previous = os.environ.get("CALIBKIT_CACHE")
    os.environ["CALIBKIT_CACHE"] = str(tmp_path_factory.mktemp("calibkit-cache"))
    yield
    if previous is None:
        os.environ.pop("CALIBKIT_CACHE", None)
    else:
        os.environ["CALIBKIT_CACHE"] = previous


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` beside the repository (reference data; tests only)."""
    if not (SHARED_DIR / "data").is_dir():
        pytest.fail(f"reference data folder {SHARED_DIR} is missing (set GAHF_SHARED_DIR)")
    return SHARED_DIR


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
