"""Ranking many submissions: cached per-submission evaluation and the ranking metric (tables: :mod:`eval.tables`)."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from calibkit.cli_support import atomic_write_text
from tqdm import tqdm

from eval.api import evaluate
from eval.boxes import GroundTruth
from eval.config import EvalConfig
from eval.errors import EvalInputError
from eval.ingest import read_submission
from eval.presets import PRIMARY_METRIC
from eval.report import dumps, summary_record
from eval.subsets import Sectors

NDS_MINUS_V = "NDS_3"


@dataclasses.dataclass
class Entry:
    """One ranked submission: its JSON-ready summary record and curves (``metrics_details`` layout)."""

    name: str
    summary: dict[str, Any]
    details: dict[str, Any]


def primary_metric(config: EvalConfig) -> str:
    """The ranking metric: NDS_5 / NDS_4 / NDS_3 by dataset, else the configured ``nd_score``."""
    name = PRIMARY_METRIC.get(config.name)
    return name if name in config.nds_variants else "nd_score"


def metric_value(summary: dict[str, Any], name: str) -> float:
    value = summary["nd_score"] if name == "nd_score" else summary["nds_variants"][name]["value"]
    return math.nan if value is None else value


def ground_truth_fingerprint(gt: GroundTruth) -> str:
    digest = hashlib.sha256("\n".join(gt.sample_tokens).encode())
    for array in (gt.boxes.translation, gt.boxes.size, gt.boxes.rotation, gt.boxes.velocity, gt.boxes.class_index,
                  gt.boxes.attribute_index, gt.boxes.num_pts, gt.ego_translation, gt.ego_rotation,
                  gt.rack_translation, gt.rack_size, gt.rack_rotation, gt.rack_sample_index):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def evaluate_submissions(gt: GroundTruth, paths: Sequence[str | Path], config: EvalConfig,
                         sectors: Sectors | None, cache_dir: Path | None, class_rule: str = "all",
                         names: Sequence[str] | None = None) -> list[Entry]:
    """Evaluate every submission against the loaded GT, reusing cached results keyed by content hash."""
    from eval import __version__

    context = json.dumps({"config": config.to_dict(), "gt": ground_truth_fingerprint(gt), "class_rule": class_rule,
                          "sectors": sectors.to_dict() if sectors else None, "version": __version__},
                         sort_keys=True, default=str).encode()
    entries = []
    bar = tqdm(paths, desc="submissions", unit="file", disable=len(paths) < 2 or not sys.stderr.isatty())
    for index, path in enumerate(bar):
        path = Path(path)
        try:
            content = path.read_bytes()
        except OSError as error:
            raise EvalInputError(f"{path}: cannot read submission: {error.strerror}") from None
        key = hashlib.sha256(context + b"\0" + content).hexdigest()
        cached = cache_dir / f"{key}.json" if cache_dir else None
        name = names[index] if names else path.stem
        if cached is not None and cached.is_file():
            record = json.loads(cached.read_text(encoding="utf-8"))
            entries.append(Entry(name=name, summary=record["summary"], details=record["details"]))
            continue
        boxes, meta = read_submission(path, config)
        result = evaluate(gt, boxes, config=config, sectors=sectors, class_rule=class_rule)
        summary = json.loads(dumps(summary_record(result, meta)))
        details = json.loads(dumps(result.curves()))
        if cached is not None:
            atomic_write_text(cached, json.dumps({"summary": summary, "details": details}))
        entries.append(Entry(name=name, summary=summary, details=details))
    return entries
