"""Leaderboard tables in the layout of the GA-HF paper (pandas; Markdown, CSV and HTML).

Tables: Method, mAP, NDS, NDS₋ᵥ, the TP errors of M, per-class AP; best value in bold, second underlined (higher is
better for mAP/NDS/AP, lower for errors); rows ranked by the preset's primary metric.  A second table gives the
per-sector primary metric in percent.
"""
from __future__ import annotations

import html
import math
from collections.abc import Sequence

import pandas as pd

from eval.config import TP_METRIC_LABELS, EvalConfig
from eval.leaderboard import NDS_MINUS_V, Entry, metric_value, primary_metric


def main_table(entries: Sequence[Entry], config: EvalConfig) -> tuple[pd.DataFrame, dict[str, bool]]:
    """(table indexed by method, {column: higher_is_better}), rows ranked by the primary metric."""
    columns: dict[str, list[float]] = {"mAP": [], "NDS": [], "NDS₋ᵥ": []}
    better = {"mAP": True, "NDS": True, "NDS₋ᵥ": True}
    for metric in config.tp_metrics:
        columns[TP_METRIC_LABELS[metric]] = []
        better[TP_METRIC_LABELS[metric]] = False
    for cls in config.class_names:
        columns[f"AP {cls}"] = []
        better[f"AP {cls}"] = True
    for entry in entries:
        s = entry.summary
        columns["mAP"].append(s["mean_ap"])
        columns["NDS"].append(s["nd_score"])
        columns["NDS₋ᵥ"].append(metric_value(s, NDS_MINUS_V) if NDS_MINUS_V in s["nds_variants"] else math.nan)
        for metric in config.tp_metrics:
            columns[TP_METRIC_LABELS[metric]].append(s["tp_errors"][metric])
        for cls in config.class_names:
            columns[f"AP {cls}"].append(s["mean_dist_aps"][cls])
    table = pd.DataFrame(columns, index=pd.Index([e.name for e in entries], name="Method"), dtype=float)
    ranking = [metric_value(e.summary, primary_metric(config)) for e in entries]
    order = sorted(range(len(entries)), key=lambda i: (-ranking[i] if math.isfinite(ranking[i]) else math.inf, i))
    return table.iloc[order], better


def sector_table(entries: Sequence[Entry], config: EvalConfig) -> pd.DataFrame | None:
    """Per-sector primary metric in percent, or None without sectors."""
    blocks = [e.summary.get("sectors") for e in entries]
    if not blocks or any(b is None for b in blocks):
        return None
    metric = primary_metric(config)
    names = list(blocks[0]["subsets"])
    rows = {e.name: [100 * metric_value(b["subsets"][n], metric) for n in names] for e, b in zip(entries, blocks)}
    return pd.DataFrame.from_dict(rows, orient="index", columns=names).rename_axis("Method")


def _ranks(column: pd.Series, higher_is_better: bool, digits: int) -> dict[str, int]:
    """{index: 1 or 2} for the best and second-best finite values as displayed (rounded to ``digits``), each only
    where one method alone holds it: a tie is marked for nobody."""
    shown = {i: round(v, digits) for i, v in column.items() if math.isfinite(v)}
    values = sorted(set(shown.values()), reverse=higher_is_better)
    holders = {v: [i for i, w in shown.items() if w == v] for v in values[:2]}
    return {found[0]: k + 1 for k, (v, found) in enumerate(holders.items()) if len(found) == 1}


def _cell(value: float, digits: int) -> str:
    return "–" if not math.isfinite(value) else f"{value:.{digits}f}"


def to_markdown(table: pd.DataFrame, better: dict[str, bool], digits: int = 3) -> str:
    """Markdown table; best in **bold**, second <u>underlined</u>."""
    ranks = {c: _ranks(table[c], better.get(c, True), digits) for c in table.columns}
    lines = ["| " + " | ".join([table.index.name or ""] + list(table.columns)) + " |",
             "|" + "---|" * (len(table.columns) + 1)]
    for name, row in table.iterrows():
        cells = []
        for column, value in row.items():
            text = _cell(value, digits)
            place = ranks[column].get(name)
            cells.append(f"**{text}**" if place == 1 else f"<u>{text}</u>" if place == 2 else text)
        lines.append("| " + " | ".join([str(name)] + cells) + " |")
    return "\n".join(lines) + "\n"


SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def metric_definitions(config: EvalConfig) -> list[str]:
    """Sentences defining the leaderboard's columns for ``config``."""
    labels = [TP_METRIC_LABELS[m] for m in config.tp_metrics]
    weight = config.mean_ap_weight
    return [f"NDS = ({weight:g}·mAP + Σ(1 − min(1, e)))/{2 * weight:g} over e in {{{', '.join(labels)}}}: "
            f"NDS{str(int(weight)).translate(SUBSCRIPTS) if float(weight).is_integer() else ''} of the "
            f"{config.name} configuration, computed as "
            "nuscenes-devkit 1.2.0 computes it.",
            "NDS₋ᵥ drops mAVE: (3·mAP + Σ(1 − min(1, e)))/6 over mATE, mASE, mAOE.",
            "AP: mean over the match distances " + ", ".join(f"{d:g}" for d in config.dist_ths) + " m; errors "
            f"(lower is better) at {config.dist_th_tp:g} m. Best in bold, second underlined, where one method alone "
            "holds the place (ties are marked for nobody)."]


def to_html(table: pd.DataFrame, better: dict[str, bool], title: str, digits: int = 3,
            notes: Sequence[str] = (), links: Sequence[tuple[str, str]] = ()) -> str:
    """A standalone HTML page: ``title`` as its heading, the ``notes`` paragraphs, the table (best in <b>, second in
    <u>) and ``links`` ``(text, href)`` to the related pages and plots."""
    ranks = {c: _ranks(table[c], better.get(c, True), digits) for c in table.columns}
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in [table.index.name or ""] + list(table.columns))
    body = []
    for name, row in table.iterrows():
        cells = []
        for column, value in row.items():
            text = html.escape(_cell(value, digits))
            place = ranks[column].get(name)
            cells.append(f"<td><b>{text}</b></td>" if place == 1 else f"<td><u>{text}</u></td>" if place == 2
                         else f"<td>{text}</td>")
        body.append(f"<tr><th>{html.escape(str(name))}</th>{''.join(cells)}</tr>")
    paragraphs = "".join(f"<p>{html.escape(note)}</p>\n" for note in notes)
    listed = "".join(f"<li><a href=\"{html.escape(href)}\">{html.escape(text)}</a></li>" for text, href in links)
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title><style>"
            "body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}td,th{padding:3px 8px;"
            "border:1px solid #ccc;text-align:right}th:first-child{text-align:left}</style></head><body>\n"
            f"<h1>{html.escape(title)}</h1>\n{paragraphs}<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n"
            + "\n".join(body) + "\n</tbody>\n</table>\n" + (f"<ul>{listed}</ul>\n" if listed else "")
            + "</body></html>\n")
