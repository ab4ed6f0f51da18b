"""``calibkit fit-ocam`` and ``calibkit fit-mei``: register with ``add_commands(subparsers)`` in calibkit's CLI."""
from __future__ import annotations

import json
from pathlib import Path

from calibkit.cli_support import UserError, parse_pattern


def _pattern(text: str) -> tuple[int, int]:
    """A board pattern whose corner order is unique (cols != rows)."""
    cols, rows = parse_pattern(text)
    if cols == rows:
        raise UserError(f"--pattern: a square pattern {text!r} has no unique corner order; use cols != rows")
    return cols, rows


def _fit(model: str):
    def handler(args) -> None:
        from calibkit.fit.pipeline import run

        if args.square <= 0:
            raise UserError(f"--square must be positive, got {args.square}")
        if not 90 < args.fov < 360:
            raise UserError(f"--fov must lie between 90 and 360 degrees, got {args.fov}")
        if args.order is not None and not 2 <= args.order <= 12:
            raise UserError(f"--order must lie between 2 and 12, got {args.order}")
        results = run(args.paths, _pattern(args.pattern), args.square, model=model, dual=args.dual_fisheye,
                      fov_deg=args.fov, order=args.order, out=Path(args.out), keep_outliers=args.keep_outliers)
        for result in results:
            state = "" if result.converged else " (DID NOT CONVERGE)"
            skipped = ", ".join(f"{f.name}: {r}" for f, r in result.rejected) or "none"
            order = "" if result.order is None else f", order {result.order}"
            print(f"{result.name}: {len(result.files)} views{order}, RMS {result.rms_px:.4f} px{state}; "
                  f"skipped: {skipped}")
            for file, reason in result.dropped:
                print(f"{result.name}: removed {file.name}: {reason}")
            for note in result.notes:
                print(f"{result.name}: warning: {note}")
        if args.dual_fisheye:
            print(f"rig: {json.loads((Path(args.out) / 'rig.json').read_text())['source']}")
        print(f"wrote {args.out}/report.html")
    return handler


def add_commands(subparsers) -> None:
    """Add ``fit-ocam`` and ``fit-mei`` to calibkit's argparse ``subparsers``."""
    for model, title in (("ocam", "OCam (Scaramuzza)"), ("mei", "MEI (unified)")):
        text = f"calibrate the {title} fisheye model from checkerboard images"
        sub = subparsers.add_parser(f"fit-{model}", help=text, description=text)
        sub.set_defaults(handler=_fit(model))
        sub.add_argument("paths", nargs="+", metavar="PATH", help="images or folders of images")
        sub.add_argument("--pattern", required=True, help="inner corners COLSxROWS (OpenCV's convention), e.g. 9x6")
        sub.add_argument("--square", type=float, required=True, help="square size in metres")
        sub.add_argument("--dual-fisheye", action="store_true",
                         help="Dur360BEV-style 2:1 frames: two lenses, each half stored rotated by 90 deg")
        sub.add_argument("--fov", type=float, default=200.0,
                         help="nominal full field of view in degrees (fallback detection, inverse polynomial range)")
        sub.add_argument("--order", type=int, help="OCam taylor order (default: chosen per lens on held-out views, "
                                                   "from 3-6, widened when the choice is 6)")
        sub.add_argument("--keep-outliers", action="store_true",
                         help="keep the corners and views the outlier rules reject (they are still reported)")
        sub.add_argument("--out", required=True, help="output folder")
