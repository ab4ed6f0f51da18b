"""``calibkit fit-ocam`` and ``calibkit fit-mei``: register with ``add_commands(subparsers)`` in calibkit's CLI."""
from __future__ import annotations

import json
from pathlib import Path



def _fit(model: str):
    def handler(args) -> None:
        from calibkit.fit.api import fit

        results = fit(model, args.paths, pattern=args.pattern, square=args.square, out=args.out,
                      dual_fisheye=args.dual_fisheye, fov_deg=args.fov, order=args.order,
                      keep_outliers=args.keep_outliers)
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
