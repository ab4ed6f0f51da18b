"""Project-wide test set-up: the shared reference data folder and an isolated ray-table cache."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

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
