"""nuScenes v1.0 store writing (datasets.md §5): deterministic tokens, per-scene fragments, the final tables.

A conversion writes each scene as one *fragment* ``<out>/.fragments/<scene name>.json`` (its rows of every table,
written atomically once the scene's sensor files are in place); the fragment is the scene's commit marker, so a
killed run resumes by skipping scenes whose fragment exists. :func:`merge_fragments` joins the fragments (shared
records such as sensors, calibrations, logs and maps are de-duplicated by token and must agree) into the 13 tables,
``splits.json`` and one 1x1 map PNG per log. Rows keep the order of scene names, so re-runs give identical bytes.
"""
from __future__ import annotations

import hashlib
import json
import uuid
from pathlib import Path

import cv2
import numpy as np
from pyquaternion import Quaternion

from calibkit.cli_support import UserError, atomic_write_bytes, atomic_write_text

TABLES = ("attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map", "sample",
          "sample_annotation", "sample_data", "scene", "sensor", "visibility")
SHARED_TABLES = ("attribute", "calibrated_sensor", "category", "log", "map", "sensor", "visibility")
FRAGMENTS = ".fragments"
TOKEN_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "https://github.com/ga-hf/converters")
NAMESPACE_BYTES = TOKEN_NAMESPACE.bytes
VISIBILITY = ({"token": "1", "level": "v0-40", "description": "visibility of whole object is between 0 and 40%"},
              {"token": "2", "level": "v40-60", "description": "visibility of whole object is between 40 and 60%"},
              {"token": "3", "level": "v60-80", "description": "visibility of whole object is between 60 and 80%"},
              {"token": "4", "level": "v80-100", "description": "visibility of whole object is between 80 and 100%"})


def token(*keys) -> str:
    """Deterministic 32-hex token: uuid5 of the stable keys joined by '/' (RFC 4122 bits set on the SHA-1 digest
    directly, as ``uuid.uuid5(TOKEN_NAMESPACE, name).hex`` but without building a UUID object)."""
    digest = bytearray(hashlib.sha1(NAMESPACE_BYTES + "/".join(map(str, keys)).encode()).digest()[:16])
    digest[6] = (digest[6] & 0x0F) | 0x50
    digest[8] = (digest[8] & 0x3F) | 0x80
    return digest.hex()


def orthonormal(rotation: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD) of a 3x3 ``rotation`` (datasets.md C1)."""
    u, _, vt = np.linalg.svd(np.asarray(rotation, dtype=np.float64))
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


def pose_record(matrix: np.ndarray) -> dict:
    """``{"translation": [3], "rotation": [w, x, y, z]}`` of a 4x4 rigid transform (rotation re-orthonormalised)."""
    quaternion = Quaternion(matrix=orthonormal(matrix[:3, :3]))
    if quaternion.w < 0:
        quaternion = -quaternion
    return {"translation": [float(v) for v in matrix[:3, 3]], "rotation": [float(v) for v in quaternion.elements]}


def yaw_quaternion(yaw: float) -> list[float]:
    """[w, x, y, z] of a rotation by ``yaw`` about +z (datasets.md §5.6)."""
    return [float(v) for v in Quaternion(axis=[0.0, 0.0, 1.0], angle=float(yaw)).elements]


def link_chain(rows: list[dict]) -> None:
    """Set ``prev``/``next`` of consecutive rows ('' at the ends)."""
    for index, row in enumerate(rows):
        row["prev"] = rows[index - 1]["token"] if index else ""
        row["next"] = rows[index + 1]["token"] if index + 1 < len(rows) else ""


def category_rows(names, descriptions: dict[str, str] | None = None) -> list[dict]:
    return [{"token": token("category", n), "name": n, "description": (descriptions or {}).get(n, "")} for n in names]


def attribute_rows(names) -> list[dict]:
    return [{"token": token("attribute", n), "name": n, "description": ""} for n in names]


def log_and_map(logfile: str, vehicle: str, date: str, location: str) -> tuple[dict, dict]:
    """One log and its map record (datasets.md C5; the PNG is written by :func:`merge_fragments`)."""
    log_token, map_token = token("log", logfile), token("map", logfile)
    log = {"token": log_token, "logfile": logfile, "vehicle": vehicle, "date_captured": date, "location": location,
           "map_token": map_token}
    return log, {"token": map_token, "log_tokens": [log_token], "category": "semantic_prior",
                 "filename": f"maps/{map_token}.png"}


def dumps(rows) -> str:
    """Canonical JSON text (sorted keys, no NaN) so equal tables give equal bytes."""
    return json.dumps(rows, sort_keys=True, allow_nan=False) + "\n"


def write_fragment(out: Path, scene_name: str, tables: dict[str, list[dict]], split: str,
                   skipped: list[dict]) -> None:
    """Commit one scene: its rows of every table, its split name and the bad input it skipped, atomically."""
    unknown = set(tables) - set(TABLES)
    if unknown:
        raise ValueError(f"unknown tables {sorted(unknown)}")
    atomic_write_text(out / FRAGMENTS / f"{scene_name}.json",
                      dumps({"scene": scene_name, "split": split, "tables": tables, "skipped": skipped}))


def fragment_done(out: Path, scene_name: str) -> bool:
    return (out / FRAGMENTS / f"{scene_name}.json").is_file()


def read_fragment(out: Path, scene_name: str) -> dict:
    path = out / FRAGMENTS / f"{scene_name}.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise UserError(f"{path}: unreadable scene fragment ({error}); delete it and run again with --resume") \
            from None


def map_png() -> bytes:
    ok, data = cv2.imencode(".png", np.zeros((1, 1), np.uint8))
    assert ok
    return data.tobytes()


def merge_fragments(out: Path, version: str, scene_names: list[str]) -> tuple[dict[str, list[dict]], list[dict]]:
    """Write ``<out>/<version>/`` (13 tables + ``splits.json``) and the map PNGs from the scene fragments, in the
    order of ``scene_names``; returns the tables and the skipped-input records of all scenes."""
    tables: dict[str, list[dict]] = {name: [] for name in TABLES}
    shared: dict[str, dict[str, dict]] = {name: {} for name in SHARED_TABLES}
    splits: dict[str, list[str]] = {}
    skipped: list[dict] = []
    for scene_name in scene_names:
        fragment = read_fragment(out, scene_name)
        skipped.extend(fragment["skipped"])
        if fragment["tables"].get("scene"):
            splits.setdefault(fragment["split"], []).append(scene_name)
        for name, rows in fragment["tables"].items():
            if name not in shared:
                tables[name].extend(rows)
                continue
            for row in rows:
                previous = shared[name].setdefault(row["token"], row)
                if previous != row:
                    raise UserError(f"{out / FRAGMENTS / (scene_name + '.json')}: {name} record {row['token']} "
                                    "differs from another scene's; convert all shards from the same source and "
                                    "program version")
    for name in SHARED_TABLES:
        tables[name] = list(shared[name].values())
    if not tables["visibility"]:
        tables["visibility"] = [dict(v) for v in VISIBILITY]
    folder = out / version
    for record in tables["map"]:
        atomic_write_bytes(out / record["filename"], map_png())
    for name in TABLES:
        atomic_write_text(folder / f"{name}.json", dumps(tables[name]))
    atomic_write_text(folder / "splits.json", dumps({k: splits[k] for k in sorted(splits)}))
    return tables, skipped

