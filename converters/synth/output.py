"""Writing a replica: a staging folder next to OUT renamed into place at the end, PNG/text/JSON helpers (files are
written on :class:`converters.background.BackgroundWriter`'s thread)."""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from calibkit.cli_support import UserError

GROUND_TRUTH_NAME = "synthetic_ground_truth.json"


@contextlib.contextmanager
def staging_folder(out: str | os.PathLike):
    """Yield a temporary folder beside ``out``; on success it is renamed to ``out`` (which must not exist or be
    an empty folder), on failure it is removed."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out}: output folder exists and is not empty")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        yield staging
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_png(path: Path, rgb: np.ndarray) -> None:
    """RGB ``(h, w, 3)`` uint8 -> PNG (deterministic cv2 encoder)."""
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError(f"PNG encoding failed for {path}")
    write_bytes(path, data.tobytes())


def write_json(path: Path, document, indent: int | None = None) -> None:
    write_text(path, json.dumps(document, indent=indent, sort_keys=True) + "\n")


def rounded(array, decimals: int = 6):
    """Nested lists of floats rounded for JSON (stable text across runs)."""
    return np.round(np.asarray(array, dtype=np.float64), decimals).tolist()
