"""Running a conversion: scene planning, sharding, resuming, workers, progress, merge and the report.

A dataset module provides ``plan_scenes(source, subsample, options) -> [ScenePlan]`` (``name``, ``split``,
``frames``; with ``--skip-bad`` a scene whose sequence-level input is bad is planned with its ``error``) and
``convert_scene(source, out, plan, options) -> SceneResult`` (``tables``, ``skipped``). With ``--skip-bad`` a bad
frame is skipped by the dataset module, a bad scene or sequence here (listed with ``"frame": null`` in the report);
without it either stops the run. Scenes are the unit of work:
``--shard I/N`` (0 <= I < N) takes every N-th scene of the sorted plan starting at I; the worker that converts a
scene commits it as a fragment (:mod:`converters.nuscenes_store`), so ``--resume`` skips it; the run that finds every
fragment present merges them into the store and writes ``conversion_report.json``. Every run records its plan
(dataset, version, all scene names, options) in ``OUT/.plan.json``, so shards converted into separate folders can be
joined by :mod:`converters.merge_cli`.
"""
from __future__ import annotations

import contextlib
import importlib
import json
import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from calibkit.cli_support import UserError, atomic_write_text
from converters.nuscenes_store import FRAGMENTS, Merged, dumps, fragment_done, merge_fragments, write_fragment
from converters.work import BadInput, SceneResult, ScenePlan, read_json

REPORT = "conversion_report.json"
PLAN = ".plan.json"


@dataclass(frozen=True)
class RunOptions:
    version: str
    subsample: int = 1
    workers: int = 1
    shard: tuple[int, int] = (0, 1)
    resume: bool = False
    progress: bool = True


def parse_shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(v) for v in text.split("/"))
    except ValueError:
        raise UserError(f"--shard: expected I/N with 0 <= I < N, got {text!r}") from None
    if not 0 <= index < count:
        raise UserError(f"--shard: expected I/N with 0 <= I < N, got {text!r}")
    return index, count


def _check_paths(source: Path, out: Path, run: RunOptions) -> None:
    if not source.is_dir():
        raise UserError(f"{source}: source dataset folder not found")
    source, resolved = source.resolve(), out.resolve()
    if resolved == source or source in resolved.parents:
        raise UserError(f"{out}: the output must lie outside the source dataset {source} (sources are never written)")
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    continuing = run.resume or run.shard[1] > 1
    if (out / run.version).exists() and not run.resume:
        raise UserError(f"{out / run.version}: a converted store exists; pass --resume to finish or verify it")
    if out.is_dir() and any(out.iterdir()) and not continuing:
        raise UserError(f"{out}: output folder is not empty; pass --resume to continue an interrupted conversion")


def _remove_temporaries(out: Path) -> None:
    """Delete the temporary files of atomic writes a killed run left behind (``.<name>.<random>.tmp``)."""
    for pattern in (f"{FRAGMENTS}/.*.tmp", "samples/*/.*.tmp", "maps/.*.tmp", "*/.*.tmp", ".*.tmp"):
        for path in out.glob(pattern):
            path.unlink(missing_ok=True)


def _convert(job) -> ScenePlan:
    """Convert one scene and commit its fragment; with ``--skip-bad`` a scene-level bad input (found while planning
    or converting) becomes an empty fragment that lists it."""
    module_name, source, out, plan, options = job
    try:
        if plan.error:
            raise BadInput(plan.error)
        result = importlib.import_module(module_name).convert_scene(source, out, plan, options)
    except BadInput as error:
        if not options.skip_bad:
            raise
        result = SceneResult(tables={}, skipped=[{"scene": plan.name, "frame": None, "error": str(error)}])
    write_fragment(out, plan.name, result.tables, plan.split, result.skipped)
    return plan


def convert(module, source: Path, out: Path, run: RunOptions, options) -> dict | None:
    """Convert ``source`` into ``out``; returns the report when the store was completed, else None."""
    _check_paths(source, out, run)
    out.mkdir(parents=True, exist_ok=True)
    _remove_temporaries(out)
    plans = sorted(module.plan_scenes(source, run.subsample, options), key=lambda p: p.name)
    if not plans:
        raise UserError(f"{source}: nothing to convert (no frames in the dataset's split lists)")
    record_plan(out, {"dataset": module.DATASET, "version": run.version, "scenes": [p.name for p in plans],
                      "options": {"subsample": run.subsample, "images": options.images,
                                  "crop": list(options.crop) if options.crop else None}})
    index, count = run.shard
    todo = [p for p in plans[index::count] if not fragment_done(out, p.name)]
    jobs = [(module.__name__, source, out, plan, options) for plan in todo]
    parallel = run.workers > 1 and len(jobs) > 1
    with tqdm(total=sum(len(p.frames) for p in todo), desc=module.DATASET, unit="frame",
              disable=not run.progress, file=sys.stderr) as bar, \
            (ProcessPoolExecutor(min(run.workers, len(jobs))) if parallel else contextlib.nullcontext()) as pool:
        for plan in (pool.map(_convert, jobs) if parallel else map(_convert, jobs)):
            bar.update(len(plan.frames))
    remaining = [p.name for p in plans if not fragment_done(out, p.name)]
    if remaining:
        print(f"{module.DATASET}: shard {index}/{count} done; {len(remaining)} of {len(plans)} scenes remain for "
              "other shards (the last shard, a run with --resume, or convertkit merge of shard folders merges the "
              "store)")
        return None
    return finish(out, module.DATASET, run.version, [p.name for p in plans])


def record_plan(out: Path, plan: dict) -> None:
    """Write the run's plan (dataset, version, every scene name, the options that shape the store) as
    ``OUT/.plan.json``, or check that it equals the plan an earlier run or shard recorded there."""
    path = out / PLAN
    if path.is_file():
        if read_plan(out) != plan:
            raise UserError(f"{path}: this folder holds a conversion with another dataset, version, scene list, "
                            "--subsample or --images; use a new output folder")
        return
    atomic_write_text(path, dumps(plan))


def read_plan(out: Path) -> dict:
    path = out / PLAN
    plan = read_json(path, "plan", "missing; not a convertkit output folder")
    if not isinstance(plan, dict) or set(plan) != {"dataset", "version", "scenes", "options"}:
        raise UserError(f"{path}: field 'dataset', 'version', 'scenes' or 'options' missing")
    return plan


def finish(out: Path, dataset: str, version: str, scene_names: list[str]) -> dict:
    """Merge every scene fragment into the store, write and print ``conversion_report.json``."""
    report = summary(merge_fragments(out, version, scene_names), dataset, version)
    atomic_write_text(out / REPORT, json.dumps(report, indent=1, sort_keys=True) + "\n")
    print(format_summary(report))
    return report


def summary(merged: Merged, dataset: str, version: str) -> dict:
    """Machine-readable totals of a store: rows per table, samples per split, boxes per class, cameras."""
    categories = {c["token"]: c["name"] for c in merged.shared["category"]}
    boxes = Counter()
    for category_token, count in merged.boxes.items():
        boxes[categories[category_token]] += count
    return {"dataset": dataset, "version": version,
            "tables": dict(sorted(merged.rows.items())), "scenes": merged.rows["scene"],
            "samples": merged.rows["sample"],
            "boxes_per_class": {name: boxes.get(name, 0) for name in sorted(categories.values())},
            "cameras": sorted(s["channel"] for s in merged.shared["sensor"] if s["modality"] == "camera"),
            "skipped": merged.skipped}


def format_summary(report: dict) -> str:
    boxes = ", ".join(f"{k} {v}" for k, v in report["boxes_per_class"].items())
    lines = [f"{report['dataset']} -> {report['version']}: {report['scenes']} scenes, {report['samples']} samples, "
             f"{report['tables']['sample_annotation']} boxes", f"  boxes per class: {boxes}",
             f"  cameras: {', '.join(report['cameras'])}"]
    if report["skipped"]:
        lines.append(f"  skipped {len(report['skipped'])} bad input(s), listed in {REPORT}")
    return "\n".join(lines)
