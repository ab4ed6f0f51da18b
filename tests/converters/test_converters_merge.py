"""``convertkit merge``: shards converted into separate folders join into the store of one unsharded run, byte for
byte; incomplete or mismatched shards stop with one line; the shard folders are only read."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_converters_reliability import metadata, snapshot

from converters.cli import main as convertkit


@pytest.fixture(scope="module")
def kitti360_shards(kitti360_replica, tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("shards")
    shards = [folder / f"shard{i}" for i in range(2)]
    for index, shard in enumerate(shards):
        assert convertkit(["kitti360", str(kitti360_replica), str(shard), "--quiet", "--shard", f"{index}/2"]) == 0
        assert not list(shard.glob("*/sample.json"))
    return shards


def test_merged_shards_equal_the_unsharded_store(kitti360_shards, kitti360_store, tmp_path):
    before = [(metadata(s), snapshot(s, False)) for s in kitti360_shards]
    assert convertkit(["merge", *map(str, kitti360_shards), str(tmp_path / "merged")]) == 0
    assert snapshot(tmp_path / "merged", False) == snapshot(kitti360_store, False)
    assert [(metadata(s), snapshot(s, False)) for s in kitti360_shards] == before
    assert convertkit(["merge", *map(str, reversed(kitti360_shards)), str(tmp_path / "again")]) == 0
    assert snapshot(tmp_path / "again", False) == snapshot(tmp_path / "merged", False)


def test_overlapping_shards_and_copied_images(fisheye3dod_replica, fisheye3dod_store, tmp_path):
    """Fisheye3DOD shards with copied images, one shard also holding a scene of the other."""
    first, second = tmp_path / "a", tmp_path / "b"
    assert convertkit(["fisheye3dod", str(fisheye3dod_replica), str(first), "--quiet", "--shard", "0/2"]) == 0
    assert convertkit(["fisheye3dod", str(fisheye3dod_replica), str(second), "--quiet", "--shard", "1/2"]) == 0
    assert convertkit(["fisheye3dod", str(fisheye3dod_replica), str(second), "--quiet", "--shard", "0/2"]) == 0
    assert convertkit(["merge", str(first), str(second), str(tmp_path / "merged")]) == 0
    assert snapshot(tmp_path / "merged", False) == snapshot(fisheye3dod_store, False)
    assert convertkit(["check", str(tmp_path / "merged")]) == 0


def test_missing_scene_stops(kitti360_shards, tmp_path, capsys):
    assert convertkit(["merge", str(kitti360_shards[0]), str(tmp_path / "merged")]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "1 of 2 scenes are in no shard" in message
    assert not (tmp_path / "merged" / "v1.0-kitti360").exists()


def test_mismatched_plans_and_fragments_stop(kitti360_shards, fisheye3dod_store, tmp_path, capsys):
    assert convertkit(["merge", str(kitti360_shards[0]), str(fisheye3dod_store), str(tmp_path / "m1")]) == 2
    assert "another plan" in capsys.readouterr().err
    changed = tmp_path / "changed"
    shutil.copytree(kitti360_shards[1], changed, symlinks=True)
    other = shutil.copytree(kitti360_shards[0], tmp_path / "other", symlinks=True)
    fragment = next((other / ".fragments").glob("*.json"))
    fragment.write_text(fragment.read_text().replace('"nbr_samples":2', '"nbr_samples":3'))
    assert convertkit(["merge", str(kitti360_shards[0]), str(other), str(changed), str(tmp_path / "m2")]) == 2
    assert "differs from" in capsys.readouterr().err


def test_bad_folders_stop(kitti360_shards, tmp_path, capsys):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    assert convertkit(["merge", *map(str, kitti360_shards), str(tmp_path / "full")]) == 2
    assert convertkit(["merge", str(tmp_path / "nowhere"), str(tmp_path / "m")]) == 2
    assert convertkit(["merge", str(tmp_path / "full"), str(tmp_path / "m")]) == 2   # no .plan.json
    assert convertkit(["merge", *map(str, kitti360_shards), str(kitti360_shards[0] / "inside")]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 4 and "not an empty folder" in errors[0] and "not found" in errors[1]
    assert ".plan.json: missing" in errors[2] and "outside the shard folder" in errors[3]


def test_shards_with_other_options_are_refused(kitti360_replica, kitti360_shards, tmp_path, capsys):
    copied = tmp_path / "copied"
    assert convertkit(["kitti360", str(kitti360_replica), str(copied), "--quiet", "--shard", "1/2",
                       "--images", "copy"]) == 0
    assert convertkit(["merge", str(kitti360_shards[0]), str(copied), str(tmp_path / "m")]) == 2
    assert "another plan" in capsys.readouterr().err
    same_folder = shutil.copytree(kitti360_shards[0], tmp_path / "same", symlinks=True)
    assert convertkit(["kitti360", str(kitti360_replica), str(same_folder), "--quiet", "--shard", "1/2",
                       "--images", "copy"]) == 2
    assert "--images" in capsys.readouterr().err
    assert not list((same_folder / ".fragments").glob("*0002-0000000003.json"))
