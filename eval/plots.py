"""Leaderboard figures (matplotlib, Agg): PR curves per class, mean TP errors, per-sector scores."""
from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from calibkit.cli_support import atomic_write_bytes  # noqa: E402

from eval.config import TP_METRIC_LABELS, EvalConfig  # noqa: E402


def _save(figure, path: Path) -> None:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    atomic_write_bytes(path, buffer.getvalue())


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


def plot_pr_curves(entries: Sequence, config: EvalConfig, out_dir: Path) -> list[Path]:
    """One PNG per class: precision vs recall, colour = submission, line style = distance threshold (two legends
    beside the axes); a class no submission matches at any threshold says so on its plot."""
    from matplotlib.lines import Line2D

    styles = ["-", "--", "-.", ":"]
    paths = []
    for cls in config.class_names:
        figure, axis = plt.subplots(figsize=(5, 4))
        matched = False
        for k, entry in enumerate(entries):
            for t, threshold in enumerate(config.dist_ths):
                curve = entry.details[f"{cls}:{float(threshold)}"]
                matched = matched or float(np.max(curve["recall"], initial=0.0)) > 0
                axis.plot(curve["recall"], curve["precision"], color=f"C{k % 10}", ls=styles[t % len(styles)])
        axis.axvline(config.min_recall, color="grey", lw=0.6)
        axis.axhline(config.min_precision, color="grey", lw=0.6)
        axis.set(title=f"{cls}: precision-recall", xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02))
        if not matched:
            axis.text(0.5, 0.5, f"no {cls} detection matches a ground-truth box\nat any threshold: AP 0 (the split "
                      f"may hold\nno {cls} boxes within {config.class_range[cls]:g} m)", ha="center", va="center",
                      fontsize="small", transform=axis.transAxes)
        methods = axis.legend([Line2D([], [], color=f"C{k % 10}") for k in range(len(entries))],
                              [entry.name for entry in entries], title="submission", fontsize="x-small",
                              title_fontsize="x-small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
        axis.add_artist(methods)
        axis.legend([Line2D([], [], color="black", ls=styles[t % len(styles)]) for t in range(len(config.dist_ths))],
                    [f"{threshold:g} m" for threshold in config.dist_ths], title="match distance",
                    fontsize="x-small", title_fontsize="x-small", loc="lower left", bbox_to_anchor=(1.02, 0.0))
        path = out_dir / f"pr_{_safe(cls)}.png"
        _save(figure, path)
        paths.append(path)
    return paths


def plot_tp_errors(entries: Sequence, config: EvalConfig, out_dir: Path) -> Path:
    """Grouped bars of the mean TP errors of M per submission."""
    metrics = list(config.tp_metrics)
    figure, axis = plt.subplots(figsize=(1.6 + 1.2 * len(metrics) * max(1, len(entries)) / 2, 3.5))
    width = 0.8 / max(1, len(entries))
    for k, entry in enumerate(entries):
        values = [entry.summary["tp_errors"][m] for m in metrics]
        values = [np.nan if v is None else v for v in values]
        axis.bar(np.arange(len(metrics)) + k * width, values, width, label=entry.name)
    axis.set_xticks(np.arange(len(metrics)) + width * (len(entries) - 1) / 2,
                    [TP_METRIC_LABELS[m] for m in metrics])
    axis.set_ylabel("error (lower is better)")
    axis.legend(fontsize="small")
    path = out_dir / "tp_errors.png"
    _save(figure, path)
    return path


def plot_sectors(table, metric_label: str, out_dir: Path) -> Path:
    """Grouped bars of the per-sector score (percent) per submission."""
    figure, axis = plt.subplots(figsize=(2 + 1.5 * len(table.columns), 3.5))
    width = 0.8 / max(1, len(table.index))
    for k, (name, row) in enumerate(table.iterrows()):
        axis.bar(np.arange(len(table.columns)) + k * width,
                 [v if math.isfinite(v) else np.nan for v in row.values], width, label=str(name))
    axis.set_xticks(np.arange(len(table.columns)) + width * (len(table.index) - 1) / 2, list(table.columns))
    axis.set_ylabel(f"{metric_label} (%)")
    axis.legend(fontsize="small")
    path = out_dir / "sectors.png"
    _save(figure, path)
    return path
