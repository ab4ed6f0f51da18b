"""The conversion pipeline with several workers: a scene's frames converted in runs on any worker give the same
tables as one run; a worker that dies ends the run with one line and keeps what was committed for --resume."""
from __future__ import annotations

import gc
import json
import os
import sys
from pathlib import Path

import pytest

from calibkit.cli_support import UserError
from converters import pipeline
from converters.work import FrameBatch, Options, ScenePlan

DATASET = "toy"
DIE = "die"                # while this file is in the source, converting frame 3 of scene "b" kills the worker


def plan_scenes(source: Path, subsample: int, options: Options) -> list[ScenePlan]:
    return [ScenePlan(f"scene-{name}", "toy_train", name, tuple(range(count)))
            for name, count in (("a", 7), ("b", 5), ("c", 1))]


def convert_frames(source: Path, out: Path, plan: ScenePlan, frames: tuple, options: Options) -> FrameBatch:
    if plan.source == "b" and 3 in frames and (source / DIE).exists():
        os._exit(1)
    return FrameBatch(records=[(frame, os.getpid()) for frame in frames])


def scene_tables(source: Path, plan: ScenePlan, records: list, options: Options) -> dict:
    return {"sample": [{"token": f"{plan.name}-{frame}", "timestamp": frame, "scene_token": plan.name}
                       for frame, _ in records]}


def run(source: Path, out: Path, workers: int, resume: bool = False):
    return pipeline.convert(sys.modules[__name__], source, out,
                            pipeline.RunOptions(version="v1.0-toy", workers=workers, progress=False, resume=resume),
                            Options())


def test_frames_in_runs_on_any_worker_give_the_tables_of_one_run(tmp_path):
    (tmp_path / "source").mkdir()
    assert run(tmp_path / "source", tmp_path / "one", 1)["samples"] == 13
    assert run(tmp_path / "source", tmp_path / "two", 2)["samples"] == 13
    tables = [json.loads((tmp_path / out / "v1.0-toy" / "sample.json").read_text()) for out in ("one", "two")]
    assert tables[0] == tables[1] and [row["timestamp"] for row in tables[0][:7]] == list(range(7))
    fragment = (tmp_path / "two" / ".fragments" / "scene-a.json").read_bytes()
    assert fragment == (tmp_path / "one" / ".fragments" / "scene-a.json").read_bytes()


def test_a_dying_worker_ends_the_run_with_one_line_and_resume_finishes(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    (source / DIE).touch()
    with pytest.raises(UserError, match="worker process died.*--resume"):
        run(source, tmp_path / "out", 2)
    assert not (tmp_path / "out" / "v1.0-toy").exists()
    assert not (tmp_path / "out" / ".fragments" / "scene-b.json").exists()
    (source / DIE).unlink()
    assert run(source, tmp_path / "out", 2, resume=True)["samples"] == 13
    assert run(source, tmp_path / "clean", 1)["samples"] == 13
    for name in ("sample", "scene", "splits"):
        assert (tmp_path / "out" / "v1.0-toy" / f"{name}.json").read_bytes() == \
            (tmp_path / "clean" / "v1.0-toy" / f"{name}.json").read_bytes()


def test_the_heap_frozen_for_a_run_is_released_after_it_even_when_it_fails(tmp_path):
    """A conversion keeps the objects that exist when it starts out of garbage collections, but only while it runs:
    a program that converts in-process gets its heap back as it was."""
    source = tmp_path / "source"
    source.mkdir()
    frozen_before = gc.get_freeze_count()
    assert run(source, tmp_path / "out", 1)["samples"] == 13
    assert gc.get_freeze_count() == frozen_before
    (source / DIE).touch()
    with pytest.raises(UserError, match="worker process died"):
        run(source, tmp_path / "dies", 2)
    assert gc.get_freeze_count() == frozen_before
