"""What every reader of a nuScenes-format store checks before using its tables (docs/store-format.md §2.1-§2.2).

Shared by the programs that read stores (``convertkit check`` and ``infos``, ``evalkit --gt STORE``, ``fusionkit``),
like :mod:`calibkit.cli_support`: each table is a list of records with a unique string ``token``; every field of
docs/store-format.md §2.1 is present with its type (finite numbers); every reference to another record resolves; and
every ``filename`` obeys the store path rule: a relative path that stays inside the store (no ``..`` component, not
absolute), so that no reader opens a file outside it. :func:`table_problems` lists what breaks these rules as
one-line messages naming the file, the record and the field; :func:`read_store_json` reads a table or
``splits.json`` as the devkit's ``json.load`` would (strict UTF-8, no byte-order mark), a key repeated within one object
refused instead of keeping the last value silently.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path, PurePosixPath

from calibkit.io.strict_json import unique_keys

# the devkit's predefined split names: their scene lists are hard-coded in the devkit, so a store names its own
PREDEFINED_SPLITS = ("train", "val", "test", "mini_train", "mini_val", "train_detect", "train_track")
# the devkit's box_velocity: the neighbouring annotations may be at most this far apart (twice with both neighbours)
MAX_VELOCITY_GAP_S = 1.5

TEXT, INTEGER, COUNT, FLAG, NUMBERS, LIST, TOKENS, FILENAME = ("text", "integer", "count", "flag", "numbers", "list",
                                                               "tokens", "path")
FIELDS = {
    "attribute": {"name": TEXT, "description": TEXT},
    "calibrated_sensor": {"sensor_token": TEXT, "translation": NUMBERS, "rotation": NUMBERS, "camera_intrinsic": LIST},
    "category": {"name": TEXT, "description": TEXT},
    "ego_pose": {"translation": NUMBERS, "rotation": NUMBERS, "timestamp": INTEGER},
    "instance": {"category_token": TEXT, "nbr_annotations": COUNT, "first_annotation_token": TEXT,
                 "last_annotation_token": TEXT},
    "log": {"logfile": TEXT, "vehicle": TEXT, "date_captured": TEXT, "location": TEXT},
    "map": {"log_tokens": TOKENS, "category": TEXT, "filename": FILENAME},
    "sample": {"timestamp": INTEGER, "scene_token": TEXT, "prev": TEXT, "next": TEXT},
    "sample_annotation": {"sample_token": TEXT, "instance_token": TEXT, "attribute_tokens": TOKENS,
                          "visibility_token": TEXT, "translation": NUMBERS, "size": NUMBERS, "rotation": NUMBERS,
                          "num_lidar_pts": COUNT, "num_radar_pts": COUNT, "prev": TEXT, "next": TEXT},
    "sample_data": {"sample_token": TEXT, "ego_pose_token": TEXT, "calibrated_sensor_token": TEXT,
                    "filename": FILENAME, "fileformat": TEXT, "width": COUNT, "height": COUNT,
                    "timestamp": INTEGER, "is_key_frame": FLAG, "prev": TEXT, "next": TEXT},
    "scene": {"name": TEXT, "description": TEXT, "log_token": TEXT, "nbr_samples": COUNT,
              "first_sample_token": TEXT, "last_sample_token": TEXT},
    "sensor": {"channel": TEXT, "modality": TEXT},
    "visibility": {"level": TEXT, "description": TEXT},
}
TABLES = tuple(sorted(FIELDS))
LENGTHS = {"translation": 3, "rotation": 4, "size": 3}
# (table, field, table its tokens name, whether '' means "none"): the links of docs/store-format.md §2.2.
REFERENCES = (
    ("calibrated_sensor", "sensor_token", "sensor", False), ("instance", "category_token", "category", False),
    ("instance", "first_annotation_token", "sample_annotation", False),
    ("instance", "last_annotation_token", "sample_annotation", False), ("map", "log_tokens", "log", False),
    ("sample", "scene_token", "scene", False), ("sample", "prev", "sample", True), ("sample", "next", "sample", True),
    ("sample_annotation", "sample_token", "sample", False), ("sample_annotation", "instance_token", "instance", False),
    ("sample_annotation", "attribute_tokens", "attribute", False),
    ("sample_annotation", "visibility_token", "visibility", False),
    ("sample_annotation", "prev", "sample_annotation", True), ("sample_annotation", "next", "sample_annotation", True),
    ("sample_data", "sample_token", "sample", False), ("sample_data", "ego_pose_token", "ego_pose", False),
    ("sample_data", "calibrated_sensor_token", "calibrated_sensor", False),
    ("sample_data", "prev", "sample_data", True), ("sample_data", "next", "sample_data", True),
    ("scene", "log_token", "log", False), ("scene", "first_sample_token", "sample", False),
    ("scene", "last_sample_token", "sample", False),
)


def read_store_json(path: Path, what: str):
    """The JSON document of a store file ``path`` (a table or ``splits.json``); ValueError with a one-line message
    naming ``path`` and ``what`` it is when it is missing, unreadable, not UTF-8, not JSON (a byte-order mark
    included), nested too deeply or repeats a key within one object."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ValueError(f"{path}: missing {what}") from None
    except OSError as error:
        raise ValueError(f"{path}: cannot read the {what} ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: {what} is not UTF-8 (byte {error.start}: {error.reason})") from None
    try:
        return json.loads(text, object_pairs_hook=unique_keys)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: {what} is not valid JSON ({error})") from None
    except RecursionError:
        raise ValueError(f"{path}: {what} is not valid JSON (nested too deeply)") from None
    except ValueError as error:
        raise ValueError(f"{path}: {what}: {error} (only the last would count)") from None


def is_record_list(rows) -> bool:
    """Whether a table's JSON document is a list of records with a string ``token``."""
    return isinstance(rows, list) and all(isinstance(r, dict) and isinstance(r.get("token"), str) for r in rows)


def inside_store(filename) -> bool:
    """The store path rule: a non-empty relative POSIX path without ``..`` components (so it stays inside)."""
    if not isinstance(filename, str) or not filename or "\\" in filename:
        return False
    path = PurePosixPath(filename)
    return not path.is_absolute() and ".." not in path.parts


def _finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _type_error(kind: str, field: str, value) -> str | None:
    """What is wrong with ``value`` as a ``kind`` field (None when nothing)."""
    if kind == TEXT:
        return None if isinstance(value, str) else "expected a string"
    if kind in (INTEGER, COUNT):
        if not isinstance(value, int) or isinstance(value, bool):
            return "expected an integer"
        return "expected an integer >= 0" if kind == COUNT and value < 0 else None
    if kind == FLAG:
        return None if isinstance(value, bool) else "expected true or false"
    if kind == NUMBERS:
        length = LENGTHS[field]
        ok = isinstance(value, list) and len(value) == length and all(map(_finite_number, value))
        return None if ok else f"expected {length} finite numbers"
    if kind == LIST:
        return None if isinstance(value, list) else "expected a list"
    if kind == TOKENS:
        return None if isinstance(value, list) and all(isinstance(v, str) for v in value) else \
            "expected a list of tokens"
    return None if inside_store(value) else \
        f"{value!r} breaks the store path rule (a relative path inside the store, without '..')"


def table_problems(folder: Path, tables: dict[str, list]) -> list[str]:
    """One-line messages for every break of the rules above in ``tables`` (table name -> JSON document) of the
    version folder ``folder``; the links are checked only once every record has its fields."""
    problems: list[str] = []

    def problem(table: str, token: str, field: str, message: str) -> None:
        problems.append(f"{folder / (table + '.json')}: record {token}: field '{field}': {message}")

    for table in TABLES:
        rows = tables.get(table)
        if not is_record_list(rows):
            problems.append(f"{folder / (table + '.json')}: must be a list of records with a string 'token'")
            continue
        for token, count in Counter(r["token"] for r in rows).items():
            if count > 1:
                problem(table, token, "token", f"used by {count} records")
        for row in rows:
            for field, kind in FIELDS[table].items():
                if field not in row:
                    problem(table, row["token"], field, "missing")
                elif (error := _type_error(kind, field, row[field])) is not None:
                    problem(table, row["token"], field, error)
    if problems:
        return problems
    tokens = {table: {r["token"] for r in tables[table]} for table in TABLES}
    for table, field, target, optional in REFERENCES:
        for row in tables[table]:
            values = row[field] if isinstance(row[field], list) else [row[field]]
            for value in values:
                if not (optional and value == "") and value not in tokens[target]:
                    problem(table, row["token"], field, f"{value!r} is not a {target} token")
    return problems


def table_folder(root: Path, version: str | None = None) -> Path:
    """The version folder holding a store's tables: ``root/version``, else ``root`` itself when it holds
    ``sample.json``, else its only sub-folder that does. ValueError with a one-line message otherwise."""
    root = Path(root)
    if version:
        folder = root / version
        if not (folder / "sample.json").is_file():
            raise ValueError(f"{folder}: no nuScenes tables (sample.json missing)")
        return folder
    if (root / "sample.json").is_file():
        return root
    candidates = sorted(p.parent for p in root.glob("*/sample.json"))
    if len(candidates) != 1:
        found = ", ".join(p.name for p in candidates) or "none"
        raise ValueError(f"{root}: expected one version folder with sample.json, found {found}; name the version "
                         "folder")
    return candidates[0]


def box_velocity(annotation: dict, annotations: dict, sample_seconds: dict) -> tuple[float, float, float]:
    """Global ``(vx, vy, vz)`` of a ``sample_annotation`` by the devkit's ``box_velocity`` rule: the displacement
    between its previous and next annotation (itself at a missing end) over their time gap, NaN for a lone
    annotation or a gap above ``MAX_VELOCITY_GAP_S`` (twice that with both neighbours); also NaN for a gap <= 0, which
    a store whose scenes' samples follow in time never has. ``annotations``: token -> row; ``sample_seconds``: sample
    token -> timestamp in seconds."""
    has_prev, has_next = annotation["prev"] != "", annotation["next"] != ""
    nan = (math.nan, math.nan, math.nan)
    if not has_prev and not has_next:
        return nan
    first = annotations[annotation["prev"]] if has_prev else annotation
    last = annotations[annotation["next"]] if has_next else annotation
    gap = sample_seconds[last["sample_token"]] - sample_seconds[first["sample_token"]]
    if gap <= 0 or gap > MAX_VELOCITY_GAP_S * (2 if has_prev and has_next else 1):
        return nan
    return tuple((b - a) / gap for a, b in zip(first["translation"], last["translation"]))
