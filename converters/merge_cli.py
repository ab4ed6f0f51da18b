"""``convertkit merge SHARD... OUT``: join conversions of ``--shard I/N`` run into separate folders into one store.

Each shard folder holds the plan of its run (``.plan.json``: dataset, version, every scene name, options), the
fragments of the scenes it converted and their sensor files. The shards must share one plan and together hold every
scene (a scene held twice must have identical fragments). OUT receives the fragments, the plan and exactly the sensor
files the fragments reference (hard links where the file system allows, else copies; image links stay links to the
same target), then the store is merged as a single run merges it, so its tables, maps and report equal an unsharded
run's byte for byte. The shard folders are only read.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from calibkit.cli_support import UserError, atomic_write_bytes
from converters.nuscenes_store import FRAGMENTS, Fragment, parse_fragment
from converters.pipeline import PLAN, finish, read_plan, record_plan


def register(subparsers) -> None:
    parser = subparsers.add_parser("merge", help="join shard output folders into one store",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("shards", type=Path, nargs="+", metavar="SHARD", help="output folders of --shard runs")
    parser.add_argument("out", type=Path, help="store root to create (must not exist or be empty)")
    parser.set_defaults(func=run)


def run(args) -> int:
    merge(args.shards, args.out)
    return 0


def merge(shards: list[Path], out: Path) -> dict:
    """Join ``shards`` into ``out``; returns the conversion report."""
    _check_folders(shards, out)
    plan = read_plan(shards[0])
    for shard in shards[1:]:
        if read_plan(shard) != plan:
            raise UserError(f"{shard / PLAN}: another plan than {shards[0] / PLAN}; merge shards of one conversion "
                            "(same source, dataset, version and options)")
    fragments = _collect_fragments(shards, plan["scenes"])
    out.mkdir(parents=True, exist_ok=True)
    for name, (shard, data) in fragments.items():
        path = shard / FRAGMENTS / f"{name}.json"
        for filename in _sensor_files(parse_fragment(data, path), path):
            _place(shard / filename, out / filename)
        atomic_write_bytes(out / FRAGMENTS / f"{name}.json", data)
    record_plan(out, plan)
    return finish(out, plan["dataset"], plan["version"], plan["scenes"])


def _check_folders(shards: list[Path], out: Path) -> None:
    resolved = out.resolve()
    for k, shard in enumerate(shards):
        if not shard.is_dir():
            raise UserError(f"{shard}: shard folder not found")
        if shard.resolve() in (earlier.resolve() for earlier in shards[:k]):
            raise UserError(f"{shard}: shard folder listed twice")
        if resolved == shard.resolve() or shard.resolve() in resolved.parents or resolved in shard.resolve().parents:
            raise UserError(f"{out}: the merged store must lie outside the shard folder {shard}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out}: exists and is not an empty folder")


def _collect_fragments(shards: list[Path], scenes: list[str]) -> dict[str, tuple[Path, bytes]]:
    """scene -> (shard holding it, fragment bytes), every scene of the plan."""
    found: dict[str, tuple[Path, bytes]] = {}
    for shard in shards:
        for name in scenes:
            path = shard / FRAGMENTS / f"{name}.json"
            if not path.is_file():
                continue
            data = path.read_bytes()
            if name in found and found[name][1] != data:
                raise UserError(f"{path}: differs from {found[name][0] / FRAGMENTS / (name + '.json')}; the shards "
                                "were converted from different sources or program versions")
            found.setdefault(name, (shard, data))
    missing = [name for name in scenes if name not in found]
    if missing:
        raise UserError(f"{', '.join(map(str, shards))}: {len(missing)} of {len(scenes)} scenes are in no shard "
                        f"(first: {missing[0]}); convert the missing --shard I/N first")
    return {name: found[name] for name in scenes}


def _sensor_files(fragment: Fragment, path: Path) -> list[str]:
    try:
        return [row["filename"] for row in fragment.rows("sample_data")]
    except (KeyError, TypeError, ValueError):
        raise UserError(f"{path}: table 'sample_data': malformed scene fragment") from None


def _place(source: Path, target: Path) -> None:
    """Link (symbolic links kept as such), hard-link or copy one sensor file, atomically."""
    if not source.is_symlink() and not source.is_file():
        raise UserError(f"{source}: sensor file of a committed scene is missing")
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.name}.merge.tmp")
    temporary.unlink(missing_ok=True)
    if source.is_symlink():
        temporary.symlink_to(os.readlink(source))
    else:
        try:
            os.link(source, temporary)
        except OSError:
            shutil.copyfile(source, temporary)
    temporary.replace(target)
