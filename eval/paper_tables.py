"""Leaderboards in the layouts of the GA-HF paper's Tables 1-5 (``evalkit leaderboard --layout paper-...``).

A submission is placed in its row by its method name (``--names`` or the file stem): a fusionkit config name
(``ga_hf_c``, ``centerpoint``, ...) gets the paper's label, modality (F = fisheye camera, L = LiDAR) and coordinate
columns from :data:`ROWS`; any other name is kept as given, with the modality read from the submission's meta.
Numbers show 3 decimals (sector NDS in percent with 2, docs/metrics.md §16); per numeric column the best displayed
value is bold and the second underlined, and a place shared by several rows marks none of them. "NDS" is the
preset's primary NDS variant (NDS_4 for KITTI-360) and NDS₋ᵥ is NDS_3.

Layouts:

* ``paper-kitti360`` (Table 1): Model, Modality, Coord., mAP, NDS, NDS₋ᵥ, mATE, mASE, mAOE, mAVE, AP car, AP bus;
  rows grouped F, L, L+F, in the paper's order within a group.
* ``paper-cross-dataset`` (Table 2): Dataset, Model, mAP, NDS₋ᵥ, mAOE; best per dataset in bold only. Each run adds
  (or replaces) the block of its preset in the table already in OUT, so running it once per dataset builds the table.
* ``paper-polar-ablation`` (Table 4): Model Config, D.A., Polar, mAP, NDS, AP car.
* ``paper-fusion-ablation`` (Table 5): Fusion Strategy, mAP, NDS, mAOE.
* ``paper-sectors`` (Table 3): Method, Right, Front, Left, Back (the 4 default sectors, NDS in %); a camera + LiDAR
  row also shows its difference to the first LiDAR-only row, ``48.71 (1.04↑)``.
"""
from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from calibkit.cli_support import atomic_write_text

from eval.config import EvalConfig
from eval.errors import EvalInputError
from eval.leaderboard import NDS_MINUS_V, Entry, metric_value, primary_metric


@dataclass(frozen=True)
class Row:
    """A method of the paper's tables: label, modality, coordinates, distortion-aware lifting, polar lifting,
    fusion strategy (Table 5)."""

    label: str
    modality: str
    coord: str
    distortion_aware: bool = False
    polar: bool = False
    fusion: str = ""


# in the paper's row order (Table 1, then the rows of Tables 2, 4 and 5)
ROWS = {
    "bevdet": Row("BEVDet", "F", "cart."),
    "dap_bevdet": Row("DAP-BEVDet", "F", "polar", True, True),
    "da_bevdet": Row("DA-BEVDet", "F", "cart.", True),
    "dap_bevdet_large": Row("DAP-BEVDet (Large)", "F", "polar", True, True),
    "fisheye_bevdet": Row("FisheyeBEVDet‡", "F", "cart.", True),
    "dap_bevdet_r18": Row("DAP-BEVDet‡", "F", "polar", True, True),
    "centerpoint": Row("CenterPoint", "L", "cart."),
    "transfusion_l": Row("TransFusion-L", "L", "cart."),
    "cylinder3d": Row("Cylinder3D", "L", "polar"),
    "cmt_l": Row("CMT-L", "L", "cart."),
    "bevfusion": Row("BEVFusion(C)", "L+F", "cart.", fusion="Concat."),
    "polar_bevfusion": Row("PolarBEVFusion(C)", "L+F", "polar"),
    "cmt": Row("CMT", "L+F", "cart."),
    "dal": Row("DAL", "L+F", "cart."),
    "ga_hf_c": Row("GA-HF (C)", "L+F", "hybrid", True, True, "DA-WCM"),
    "ga_hf_t": Row("GA-HF (T)", "L+F", "hybrid", True, True),
    "ga_hf_concat": Row("GA-HF (C), concatenation", "L+F", "hybrid", True, True, "Concat."),
    "ga_hf_se": Row("GA-HF (C), SELayer", "L+F", "hybrid", True, True, "SELayer"),
    "ga_hf_gated": Row("GA-HF (C), gated attention", "L+F", "hybrid", True, True, "Gated-Attn."),
    "ga_hf_crossattn": Row("GA-HF (C), cross-attention", "L+F", "hybrid", True, True, "Cross-Attn."),
}
MODALITY_ORDER = ("F", "L", "L+F")
FUSION_ORDER = ("bevfusion", "ga_hf_concat", "ga_hf_se", "ga_hf_gated", "ga_hf_crossattn", "ga_hf_c")  # Table 5
DATASET_LABELS = {"kitti360": "KITTI-360", "fisheye3dod": "Fisheye3DOD", "dur360bev": "Dur360BEV",
                  "nuscenes": "nuScenes"}
SECTOR_ORDER = ("Right", "Front", "Left", "Back")
LAYOUTS = ("paper-kitti360", "paper-cross-dataset", "paper-polar-ablation", "paper-fusion-ablation", "paper-sectors")


@dataclass
class Table:
    """Rows of text and numeric cells; ``better[column]`` is True (higher is better) or False for numeric columns,
    ``blocks`` groups row positions ranked separately (all rows by default); ``underline`` marks second places."""

    columns: list[str]
    rows: list[list]
    better: dict[str, bool]
    digits: int = 3
    blocks: list[list[int]] | None = None
    underline: bool = True
    notes: dict[tuple[int, str], str] | None = None  # (row, column) -> text after the number


def row_of(entry: Entry) -> Row:
    """The paper's row of a submission: from :data:`ROWS` by name, else its name and the meta's modality."""
    if entry.name in ROWS:
        return ROWS[entry.name]
    meta = entry.summary.get("meta") or {}
    modality = "+".join(m for m, used in (("L", meta.get("use_lidar")), ("F", meta.get("use_camera"))) if used)
    return Row(entry.name, modality or "–", "–")


def _order(entries: Sequence[Entry], by_modality: bool = False, names: Sequence[str] = tuple(ROWS)) -> list[Entry]:
    """Methods in the order of ``names`` (the paper's), then the others as given; grouped F, L, L+F when
    ``by_modality``."""
    names = list(names)
    position = {id(e): (names.index(e.name) if e.name in ROWS else len(names) + i) for i, e in enumerate(entries)}
    group = {id(e): (MODALITY_ORDER.index(row_of(e).modality) if row_of(e).modality in MODALITY_ORDER
                     else len(MODALITY_ORDER)) if by_modality else 0 for e in entries}
    return sorted(entries, key=lambda e: (group[id(e)], position[id(e)]))


def _nds(summary: dict, config: EvalConfig) -> float:
    return metric_value(summary, primary_metric(config))


def _nds_minus_v(summary: dict) -> float:
    return metric_value(summary, NDS_MINUS_V) if NDS_MINUS_V in summary["nds_variants"] else math.nan


def _class_ap(summary: dict, name: str) -> float:
    """AP of the class called ``name`` in any capitalisation (``car`` / ``Car``), nan when the preset lacks it."""
    for cls, value in summary["mean_dist_aps"].items():
        if cls.lower() == name:
            return value
    return math.nan


def kitti360_table(entries: Sequence[Entry], config: EvalConfig) -> Table:
    """Table 1."""
    columns = ["Model", "Modality", "Coord.", "mAP", "NDS", "NDS₋ᵥ", "mATE", "mASE", "mAOE", "mAVE", "AP car",
               "AP bus"]
    better = {"mAP": True, "NDS": True, "NDS₋ᵥ": True, "mATE": False, "mASE": False, "mAOE": False, "mAVE": False,
              "AP car": True, "AP bus": True}
    rows = []
    for entry in _order(entries, by_modality=True):
        s, row = entry.summary, row_of(entry)
        errors = [s["tp_errors"].get(m, math.nan) for m in ("trans_err", "scale_err", "orient_err", "vel_err")]
        rows.append([row.label, row.modality, row.coord, s["mean_ap"], _nds(s, config), _nds_minus_v(s), *errors,
                     _class_ap(s, "car"), _class_ap(s, "bus")])
    return Table(columns, rows, better)


def cross_dataset_rows(entries: Sequence[Entry], config: EvalConfig) -> list[list]:
    """Table 2's rows for this preset: dataset, ``label (modality)``, mAP, NDS₋ᵥ, mAOE."""
    dataset = DATASET_LABELS.get(config.name, config.name)
    rows = []
    for entry in _order(entries, by_modality=True):
        s, row = entry.summary, row_of(entry)
        rows.append([dataset, f"{row.label} ({row.modality})", s["mean_ap"], _nds_minus_v(s),
                     s["tp_errors"].get("orient_err", math.nan)])
    return rows


def cross_dataset_table(rows: list[list]) -> Table:
    """Table 2 from the rows of every dataset run so far, ranked per dataset, best in bold only."""
    blocks: dict[str, list[int]] = {}
    for index, row in enumerate(rows):
        blocks.setdefault(row[0], []).append(index)
    return Table(["Dataset", "Model", "mAP", "NDS₋ᵥ", "mAOE"], rows, {"mAP": True, "NDS₋ᵥ": True, "mAOE": False},
                 blocks=list(blocks.values()), underline=False)


def polar_ablation_table(entries: Sequence[Entry], config: EvalConfig) -> Table:
    """Table 4."""
    rows = []
    for entry in _order(entries):
        s, row = entry.summary, row_of(entry)
        rows.append([row.label, "✓" if row.distortion_aware else "-", "✓" if row.polar else "-", s["mean_ap"],
                     _nds(s, config), _class_ap(s, "car")])
    return Table(["Model Config", "D.A.", "Polar", "mAP", "NDS", "AP car"], rows,
                 {"mAP": True, "NDS": True, "AP car": True})


def fusion_ablation_table(entries: Sequence[Entry], config: EvalConfig) -> Table:
    """Table 5."""
    rows = []
    for entry in _order(entries, names=FUSION_ORDER):
        s, row = entry.summary, row_of(entry)
        rows.append([row.fusion or row.label, s["mean_ap"], _nds(s, config),
                     s["tp_errors"].get("orient_err", math.nan)])
    return Table(["Fusion Strategy", "mAP", "NDS", "mAOE"], rows, {"mAP": True, "NDS": True, "mAOE": False})


def sectors_table(entries: Sequence[Entry], config: EvalConfig) -> Table:
    """Table 3: the primary NDS per sector in percent, the camera + LiDAR rows with their gain over LiDAR only."""
    blocks = [e.summary.get("sectors") for e in entries]
    if any(b is None or set(b["subsets"]) != set(SECTOR_ORDER) for b in blocks):
        raise EvalInputError("--layout paper-sectors needs the 4 default sectors (--sectors 4)")
    ordered = _order(entries, by_modality=True)
    metric = primary_metric(config)
    values = [[100 * metric_value(e.summary["sectors"]["subsets"][name], metric) for name in SECTOR_ORDER]
              for e in ordered]
    rows = [[row_of(e).label, *v] for e, v in zip(ordered, values)]
    lidar = next((v for e, v in zip(ordered, values) if row_of(e).modality == "L"), None)
    notes = {}
    for index, entry in enumerate(ordered):
        if lidar is not None and row_of(entry).modality == "L+F":
            for name, value, reference in zip(SECTOR_ORDER, values[index], lidar):
                delta = round(value, 2) - round(reference, 2)
                if math.isfinite(delta):
                    notes[(index, name)] = f"({abs(delta):.2f}{'↑' if delta >= 0 else '↓'})"
    return Table(["Method", *SECTOR_ORDER], rows, {name: True for name in SECTOR_ORDER}, digits=2, notes=notes)


def marks(table: Table) -> dict[tuple[int, str], int]:
    """{(row, column): 1 (best) or 2 (second)} per numeric column and block, on the displayed values; a place held
    by more than one row is not marked."""
    result = {}
    for column, higher in table.better.items():
        position = table.columns.index(column)
        for block in table.blocks or [list(range(len(table.rows)))]:
            shown = {i: round(table.rows[i][position], table.digits) for i in block
                     if math.isfinite(table.rows[i][position])}
            distinct = sorted(set(shown.values()), reverse=higher)[: 2 if table.underline else 1]
            for place, value in enumerate(distinct, start=1):
                holders = [i for i, v in shown.items() if v == value]
                if len(holders) == 1:
                    result[(holders[0], column)] = place
    return result


def _text(table: Table, index: int, column: str, value) -> str:
    if column not in table.better:
        return str(value)
    text = "–" if not math.isfinite(value) else f"{value:.{table.digits}f}"
    note = (table.notes or {}).get((index, column))
    return f"{text} {note}" if note else text


def to_markdown(table: Table) -> str:
    """Markdown; best in **bold**, second <u>underlined</u>."""
    placed = marks(table)
    lines = ["| " + " | ".join(table.columns) + " |", "|" + "---|" * len(table.columns)]
    for index, row in enumerate(table.rows):
        cells = []
        for column, value in zip(table.columns, row):
            text, place = _text(table, index, column, value), placed.get((index, column))
            cells.append(f"**{text}**" if place == 1 else f"<u>{text}</u>" if place == 2 else text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_html(table: Table, title: str) -> str:
    """A standalone HTML table; best in <b>, second in <u>."""
    placed = marks(table)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table.columns)
    body = []
    for index, row in enumerate(table.rows):
        cells = []
        for column, value in zip(table.columns, row):
            text, place = html.escape(_text(table, index, column, value)), placed.get((index, column))
            cells.append(f"<td><b>{text}</b></td>" if place == 1 else f"<td><u>{text}</u></td>" if place == 2
                         else f"<td>{text}</td>")
        body.append(f"<tr>{''.join(cells)}</tr>")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title></head><body>\n"
            f"<table border=\"1\">\n<thead><tr>{head}</tr></thead>\n<tbody>\n" + "\n".join(body)
            + "\n</tbody>\n</table>\n</body></html>\n")


def to_frame(table: Table):
    """The table as a pandas DataFrame (pandas is imported only here and in :func:`write_layout`)."""
    import pandas as pd

    return pd.DataFrame(table.rows, columns=table.columns)


BUILDERS = {"paper-kitti360": kitti360_table, "paper-polar-ablation": polar_ablation_table,
            "paper-fusion-ablation": fusion_ablation_table, "paper-sectors": sectors_table}


def write_layout(layout: str, entries: Sequence[Entry], config: EvalConfig, out: Path) -> str:
    """Write OUT/<layout>.md, .csv and .html; returns the Markdown."""
    if layout == "paper-cross-dataset":
        rows = cross_dataset_rows(entries, config)
        previous = out / f"{layout}.csv"
        if previous.is_file():  # keep the other datasets' blocks
            import pandas as pd

            dataset = rows[0][0] if rows else None
            kept = pd.read_csv(previous, keep_default_na=False, na_values=[""])
            rows = [list(r) for r in kept.itertuples(index=False) if r[0] != dataset] + rows
        table = cross_dataset_table(rows)
    else:
        table = BUILDERS[layout](entries, config)
    title = f"{layout} ({DATASET_LABELS.get(config.name, config.name)})"
    markdown = to_markdown(table)
    atomic_write_text(out / f"{layout}.md", f"# {title}\n\n" + markdown)
    atomic_write_text(out / f"{layout}.csv", to_frame(table).to_csv(index=False, float_format="%.17g"))
    atomic_write_text(out / f"{layout}.html", to_html(table, title))
    return markdown
