"""Python form of ``calibkit fit-ocam`` / ``fit-mei``: the same checks and fit, returning the results.

    import calibkit
    lenses = calibkit.fit_ocam(["boards/"], pattern="9x6", square=0.05, out="calibration", dual_fisheye=True)
    lenses[0].camera, lenses[0].rms_px, lenses[0].dropped

Bad input raises :class:`calibkit.cli_support.UserError` with the command's one-line message.
"""
from __future__ import annotations

from pathlib import Path

from calibkit.cli_support import UserError, parse_pattern


def board_pattern(pattern) -> tuple[int, int]:
    """``"COLSxROWS"`` or ``(cols, rows)`` inner corners whose corner order is unique (cols != rows)."""
    cols, rows = parse_pattern(pattern) if isinstance(pattern, str) else tuple(int(v) for v in pattern)
    if cols == rows:
        raise UserError(f"--pattern: a square pattern {pattern!r} has no unique corner order; use cols != rows")
    return cols, rows


def fit(model: str, paths, *, pattern, square: float, out, dual_fisheye: bool = False, fov_deg: float = 200.0,
        order: int | None = None, keep_outliers: bool = False, progress: bool = True) -> list:
    """Calibrate ``model`` (``ocam`` or ``mei``) from the board images or folders ``paths`` into ``out``: one
    :class:`calibkit.fit.pipeline.LensResult` per lens (``order`` None: chosen per lens on held-out views)."""
    from calibkit.fit.pipeline import run

    if model not in ("ocam", "mei"):
        raise UserError(f"model: expected ocam or mei, got {model!r}")
    if not 0 < square < float("inf"):
        raise UserError(f"--square must be positive, got {square}")
    if not 90 < fov_deg < 360:
        raise UserError(f"--fov must lie between 90 and 360 degrees, got {fov_deg}")
    if order is not None and not 2 <= order <= 12:
        raise UserError(f"--order must lie between 2 and 12, got {order}")
    return run([str(p) for p in paths], board_pattern(pattern), square, model=model, dual=dual_fisheye,
               fov_deg=fov_deg, order=order, out=Path(out), progress=progress, keep_outliers=keep_outliers)


def fit_ocam(paths, **options) -> list:
    """:func:`fit` of the OCam model."""
    return fit("ocam", paths, **options)


def fit_mei(paths, **options) -> list:
    """:func:`fit` of the MEI model."""
    return fit("mei", paths, **options)
