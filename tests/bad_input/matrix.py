"""What every row of a bad-input matrix asserts, and the store damage shared by the commands that read stores."""
from __future__ import annotations

import hashlib
import json
import math
import re
import shutil
from pathlib import Path

VERSION = "v1.0-kitti360"


def one_error_line(capsys, prog: str, *needles: str, prefix: bool = True) -> str:
    """The single stderr line of a refused input: ``PROG: error: ...`` (``prefix``; argparse's ``PROG COMMAND: error:
    ...`` too) naming every needle, no traceback."""
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not prefix or re.match(rf"{prog}( [a-z0-9-]+)?: error: ", lines[0]), lines[0]
    assert all(needle in lines[0] for needle in needles), (needles, lines[0])
    return lines[0]


def exit_code(main, argv: list[str]) -> int:
    """``main(argv)``, or the code of the SystemExit that argparse raises for a malformed command line."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


def tree_digest(root: Path) -> dict[str, str]:
    """Relative path -> sha256 of every file below ``root`` (links followed): equal digests, untouched output."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def copy_store(store: Path, to: Path) -> Path:
    shutil.copytree(store, to, symlinks=True)
    return to


def _rows(table: str, change):
    """Damage: ``change(rows)`` on a table's JSON list."""
    def damage(folder: Path) -> Path:
        path = folder / f"{table}.json"
        rows = json.loads(path.read_text())
        change(rows)
        path.write_text(json.dumps(rows))
        return path
    return damage


def _bytes(table: str, change):
    """Damage: ``change(data)`` on a table's bytes."""
    def damage(folder: Path) -> Path:
        path = folder / f"{table}.json"
        path.write_bytes(change(path.read_bytes()))
        return path
    return damage


def _missing(table: str):
    def damage(folder: Path) -> Path:
        path = folder / f"{table}.json"
        path.unlink()
        return path
    return damage


def _first(field: str, value):
    return lambda rows: rows[0].update({field: value})


def _repeat_key(data: bytes) -> bytes:
    return data.replace(b'"token":', b'"token":"x","token":', 1)


def _split_twice(splits: dict) -> None:
    splits["kitti360_val"] *= 2


# class -> (damage of the version folder returning the file it damaged, words of the message). Every reader of a
# store (check, infos, evalkit --gt STORE, fusionkit --data STORE) refuses each with one line naming the file.
STORE_DAMAGE = {
    "missing table": (_missing("instance"), "table"),
    "empty table": (_bytes("sample", lambda d: b""), "not valid JSON"),
    "truncated table": (_bytes("sample_annotation", lambda d: d[:len(d) // 2]), "not valid JSON"),
    "non-finite translation": (_rows("ego_pose", _first("translation", [math.nan, 0.0, 0.0])),
                               "field 'translation': expected 3 finite numbers"),
    "infinite size": (_rows("sample_annotation", _first("size", [1.0, math.inf, 1.0])),
                      "field 'size': expected 3 finite numbers"),
    "wrong type": (_rows("sample_annotation", _first("size", "large")), "field 'size': expected 3 finite numbers"),
    "string timestamp": (_rows("sample", _first("timestamp", "noon")), "field 'timestamp': expected an integer"),
    "negative count": (_rows("sample_annotation", _first("num_lidar_pts", -3)),
                       "field 'num_lidar_pts': expected an integer >= 0"),
    "wrong count": (_rows("ego_pose", _first("rotation", [1.0, 0.0, 0.0])),
                    "field 'rotation': expected 4 finite numbers"),
    "table not a list": (_bytes("scene", lambda d: b'{"token": "a"}'), "must be a list of records"),
    "duplicate token": (_rows("sample", lambda rows: rows.append(dict(rows[0]))), "field 'token': used by 2 records"),
    "duplicate key": (_bytes("log", _repeat_key), "key 'token' appears twice"),
    "dangling reference": (_rows("sample_annotation", _first("instance_token", "nope")),
                           "field 'instance_token': 'nope' is not a instance token"),
    "non-UTF-8 table": (_bytes("scene", lambda d: d.replace(b'"name":"', b'"name":"\xff', 1)), "invalid start byte"),
    "nested too deeply": (_bytes("visibility", lambda d: b"[" * 100_000 + b"]" * 100_000), "nested too deeply"),
    "byte-order mark": (_bytes("sample", lambda d: b"\xef\xbb\xbf" + d), "BOM"),
    "filename leaving the store": (_rows("sample_data", _first("filename", "../outside.pcd.bin")),
                                   "store path rule"),
    "absolute filename": (_rows("sample_data", _first("filename", "/etc/hostname")), "store path rule"),
}

# Damage of splits.json (the split a command reads: kitti360_val).
SPLIT_DAMAGE = {
    "missing splits file": (_missing("splits"), "splits file"),
    "truncated splits file": (_bytes("splits", lambda d: d[:10]), "not valid JSON"),
    "scene listed twice": (_rows("splits", _split_twice), "listed 2 times"),
    "unknown scene": (_rows("splits", lambda s: s.update(kitti360_val=["no-such-scene"])), "kitti360_val"),
    "scene of wrong type": (_rows("splits", lambda s: s.update(kitti360_val=[["nested"]])), "kitti360_val"),
}
