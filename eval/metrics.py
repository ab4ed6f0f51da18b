"""Aggregated metrics with the devkit's ``DetectionMetrics`` semantics, NDS variants and breakdown subsets."""
from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np

from eval.config import TP_METRIC_NAMES, EvalConfig
from eval.core import PassResult
from eval.curves import RECALL_GRID

CLASS_RULES = ("all", "with_gt")
"""How classes enter the means: ``all`` = devkit (classes without GT count with AP 0), ``with_gt`` = only classes
that have GT in the evaluated (sub)set."""


def tp_score(error: float) -> float:
    """max(0, 1 − error) with Python's ``max``, so a NaN mean error scores 0 as in the devkit."""
    return max(0.0, 1.0 - error)


def nan_mean(values: list[float]) -> float:
    """numpy ``nanmean`` without the all-NaN warning (the result is NaN then)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmean(values))


def nds_k(mean_ap: float, mean_tp_errors: dict[str, float], metrics: tuple[str, ...]) -> float:
    """NDS_k = (k·mAP + Σ_{m∈S_k} (1 − min(1, mTP_m))) / (2k), k = |S_k|; NaN mTP scores 0."""
    k = len(metrics)
    return float(k * mean_ap + np.sum([tp_score(mean_tp_errors[m]) for m in metrics])) / float(2 * k)


@dataclasses.dataclass
class EvaluationResult:
    """Metrics of one submission on one (sub)set of boxes.

    ``sectors`` and ``range_bands`` map subset names to their own results (each with the full metric set).
    """

    config: EvalConfig
    passes: PassResult
    class_rule: str = "all"
    eval_time: float = 0.0
    sectors: dict[str, "EvaluationResult"] = dataclasses.field(default_factory=dict)
    range_bands: dict[str, "EvaluationResult"] = dataclasses.field(default_factory=dict)
    subset_definitions: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def included_classes(self) -> tuple[str, ...]:
        """Classes that enter the means under ``class_rule``."""
        if self.class_rule == "all":
            return self.config.class_names
        return tuple(c for c, n in zip(self.config.class_names, self.passes.gt_counts) if n > 0)

    @property
    def label_aps(self) -> dict[str, dict[float, float]]:
        return {c: {d: float(self.passes.label_aps[i, j]) for j, d in enumerate(self.config.dist_ths)}
                for i, c in enumerate(self.config.class_names)}

    def all_label_tp_errors(self) -> dict[str, dict[str, float]]:
        """Per-class errors of all five TP metrics (the NaN table applied)."""
        return {c: {m: float(self.passes.label_tp_errors[i, k]) for k, m in enumerate(TP_METRIC_NAMES)}
                for i, c in enumerate(self.config.class_names)}

    @property
    def label_tp_errors(self) -> dict[str, dict[str, float]]:
        """Per-class errors of the configured TP metrics M."""
        every = self.all_label_tp_errors()
        return {c: {m: every[c][m] for m in self.config.tp_metrics} for c in every}

    @property
    def mean_dist_aps(self) -> dict[str, float]:
        aps = self.label_aps
        return {c: float(np.mean(list(aps[c].values()))) for c in self.included_classes}

    @property
    def mean_ap(self) -> float:
        values = list(self.mean_dist_aps.values())
        return float(np.mean(values)) if values else 0.0

    def all_tp_errors(self) -> dict[str, float]:
        """Class-mean (nanmean) of all five TP metrics over the included classes."""
        every = self.all_label_tp_errors()
        classes = self.included_classes
        return {m: (nan_mean([every[c][m] for c in classes]) if classes else float("nan")) for m in TP_METRIC_NAMES}

    @property
    def tp_errors(self) -> dict[str, float]:
        every = self.all_tp_errors()
        return {m: every[m] for m in self.config.tp_metrics}

    @property
    def tp_scores(self) -> dict[str, float]:
        return {m: tp_score(e) for m, e in self.tp_errors.items()}

    @property
    def nd_score(self) -> float:
        """The devkit's NDS with the configured weight w and metrics M: (w·mAP + Σ scores) / (w + |M|)."""
        scores = self.tp_scores
        total = float(self.config.mean_ap_weight * self.mean_ap + np.sum(list(scores.values())))
        return total / float(self.config.mean_ap_weight + len(scores))

    @property
    def nds_variants(self) -> dict[str, float]:
        errors = self.all_tp_errors()
        mean_ap = self.mean_ap
        return {name: nds_k(mean_ap, errors, metrics) for name, metrics in self.config.nds_variants.items()}

    def counts(self) -> dict[str, dict[str, int]]:
        """GT boxes and predictions per class after filtering (and subset selection)."""
        return {"gt": {c: int(n) for c, n in zip(self.config.class_names, self.passes.gt_counts)},
                "pred": {c: int(n) for c, n in zip(self.config.class_names, self.passes.pred_counts)}}

    def curves(self) -> dict[str, dict[str, list[float]]]:
        """The devkit's ``metrics_details`` layout: ``"class:threshold"`` -> 101-point curves."""
        details = {}
        curves = self.passes.curves
        for i, c in enumerate(self.config.class_names):
            for j, d in enumerate(self.config.dist_ths):
                entry = {"recall": RECALL_GRID.tolist(), "precision": curves.precision[i, j].tolist(),
                         "confidence": curves.confidence[i, j].tolist()}
                for k, m in enumerate(TP_METRIC_NAMES):
                    entry[m] = curves.errors[i, j, k].tolist()
                details[f"{c}:{float(d)}"] = entry
        return details

    def summary(self, include_subsets: bool = True) -> dict[str, Any]:
        """The devkit's ``metrics_summary`` keys plus ``nds_variants``, ``counts``, ``class_rule`` and subsets.
        Floats are full precision; NaN stays NaN here (``eval.report`` writes it as null)."""
        label_aps = {c: {str(float(d)): v for d, v in aps.items()} for c, aps in self.label_aps.items()}
        out: dict[str, Any] = {
            "label_aps": label_aps,
            "mean_dist_aps": self.mean_dist_aps,
            "mean_ap": self.mean_ap,
            "label_tp_errors": self.label_tp_errors,
            "tp_errors": self.tp_errors,
            "tp_scores": self.tp_scores,
            "nd_score": self.nd_score,
            "eval_time": self.eval_time,
            "cfg": self.config.to_dict(),
            "nds_variants": {name: {"value": value, "tp_metrics": list(self.config.nds_variants[name])}
                             for name, value in self.nds_variants.items()},
            "all_tp_errors": self.all_tp_errors(),
            "counts": self.counts(),
            "class_rule": self.class_rule,
        }
        if include_subsets:
            out["sectors"] = self._subset_summary("sectors", self.sectors)
            out["range_bands"] = self._subset_summary("range_bands", self.range_bands)
        return out

    def _subset_summary(self, kind: str, subsets: dict[str, "EvaluationResult"]) -> dict[str, Any] | None:
        if kind not in self.subset_definitions:
            return None
        block = {"definition": self.subset_definitions[kind], "class_rule": self.class_rule, "subsets": {}}
        for name, result in subsets.items():
            summary = result.summary(include_subsets=False)
            del summary["cfg"]
            block["subsets"][name] = summary
        return block
