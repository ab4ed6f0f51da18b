"""Writing results: ``metrics_summary.json`` / ``metrics_details.json`` (NaN as null) and the console summary."""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from calibkit.cli_support import atomic_write_files

from eval.config import TP_METRIC_LABELS, TP_METRIC_NAMES
from eval.metrics import EvaluationResult

NAN_ENCODING = "NaN and infinite values are written as null"


def json_ready(value: Any) -> Any:
    """Replace NaN/±inf floats by None recursively (strict JSON; the documented NaN encoding)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    return value


def dumps(value: Any) -> str:
    return json.dumps(json_ready(value), indent=2, allow_nan=False) + "\n"


def summary_record(result: EvaluationResult, meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The full ``metrics_summary.json`` content: devkit keys, extensions, meta and provenance."""
    from eval import __version__

    record = result.summary()
    record["meta"] = dict(meta or {})
    record["provenance"] = {"evaluator": f"eval {__version__}", "reference": "nuscenes-devkit 1.2.0",
                            "compatibility": "devkit-identical (nuScenes-compatible coverage rule)",
                            "nan_encoding": NAN_ENCODING}
    return record


def write_evaluation(result: EvaluationResult, out_dir: str | Path, meta: Mapping[str, Any] | None = None) -> None:
    """Write ``metrics_summary.json`` and ``metrics_details.json`` (101-point curves per class:threshold)."""
    out_dir = Path(out_dir)
    atomic_write_files({out_dir / "metrics_summary.json": dumps(summary_record(result, meta)).encode("utf-8"),
                        out_dir / "metrics_details.json": dumps(result.curves()).encode("utf-8")})


def _number(value: float, digits: int = 4) -> str:
    return "nan" if not math.isfinite(value) else f"{value:.{digits}f}"


def format_summary(result: EvaluationResult) -> str:
    """Console text in the devkit's layout plus NDS variants and subset NDS."""
    lines = [f"mAP: {_number(result.mean_ap)}"]
    lines += [f"{TP_METRIC_LABELS[m]}: {_number(v)}" for m, v in result.tp_errors.items()]
    lines.append(f"NDS: {_number(result.nd_score)}")
    lines += [f"{name}: {_number(value)}" for name, value in result.nds_variants.items()]
    lines.append(f"Eval time: {result.eval_time:.2f}s")
    lines += ["", "Per-class results:",
              "%-20s\t%-6s\t" % ("Object Class", "AP") + "\t".join(f"{TP_METRIC_LABELS[m][1:]:<6}"
                                                                       for m in TP_METRIC_NAMES)]
    errors = result.all_label_tp_errors()
    for name, ap in zip(result.config.class_names, result.passes.label_aps.mean(axis=1)):
        lines.append("%-20s\t%-6s\t" % (name, _number(float(ap), 3))
                     + "\t".join(f"{_number(errors[name][m], 3):<6}" for m in TP_METRIC_NAMES))
    for title, subsets in (("Sectors", result.sectors), ("Range bands", result.range_bands)):
        if subsets:
            lines += ["", f"{title} (NDS / " + " / ".join(result.config.nds_variants) + "):"]
            for name, sub in subsets.items():
                lines.append(f"  {name:<16} {_number(sub.nd_score)}  "
                             + "  ".join(_number(v) for v in sub.nds_variants.values()))
    return "\n".join(lines)
