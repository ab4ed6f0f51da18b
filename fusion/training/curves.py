"""Loss curves of a run as CSV and PNG (matplotlib, Agg), both written atomically."""
from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path

from calibkit.cli_support import atomic_write_text


def write_csv(path: str | os.PathLike, rows: list[dict[str, float]]) -> None:
    """One row per logged step; columns are the union of the row keys, ``step`` first."""
    columns = sorted({key for row in rows for key in row}, key=lambda k: (k != "step", k))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())


def write_png(path: str | os.PathLike, rows: list[dict[str, float]], title: str) -> None:
    """Every loss column against the step, log-scaled y."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.ticker import FuncFormatter

    figure, axis = plt.subplots(figsize=(7, 4))
    steps = [row["step"] for row in rows]
    for key in sorted({k for row in rows for k in row if k.startswith("loss/")}):
        axis.plot(steps, [row.get(key, float("nan")) for row in rows], label=key[5:])
    axis.set_xlabel("step")
    axis.set_ylabel("loss")
    axis.set_yscale("log")
    plain = FuncFormatter(lambda value, _: f"{value:g}")  # 6, 0.5: not 6x10^0
    axis.yaxis.set_major_formatter(plain)
    axis.yaxis.set_minor_formatter(FuncFormatter(
        lambda value, _: f"{value:g}" if round(value / 10 ** math.floor(math.log10(value))) in (2, 5) else ""))
    axis.set_title(title)
    axis.legend(loc="upper right")
    axis.grid(alpha=0.3)
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        figure.savefig(tmp, dpi=100, bbox_inches="tight")
        os.replace(tmp, path)
    finally:
        plt.close(figure)
        Path(tmp).unlink(missing_ok=True)
