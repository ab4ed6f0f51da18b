"""Convert a dataset into a nuScenes v1.0 store (OUT/VERSION tables, samples/, maps/, conversion_report.json).

``convertkit kitti360|dur360bev|fisheye3dod SRC OUT [--version NAME] [--subsample K] [--images link|copy|crop WxH]
[--workers N] [--shard I/N] [--resume] [--skip-bad] [--follow-symlinks]``; Dur360BEV also takes ``--calibration
FILE``. A source file that is a symbolic link leading outside the dataset root is refused unless
``--follow-symlinks``.
"""
from __future__ import annotations

from pathlib import Path

from converters.api import CONVERTERS, WITH_CALIBRATION, convert


def register(subparsers) -> None:
    for dataset, (_, version) in CONVERTERS.items():
        parser = subparsers.add_parser(dataset, help=f"convert {dataset} into a nuScenes v1.0 store",
                                       description=__doc__.splitlines()[0])
        parser.add_argument("source", type=Path, help="dataset root (read only)")
        parser.add_argument("out", type=Path, help="store root (dataroot); tables go to OUT/VERSION")
        parser.add_argument("--version", default=version, help=f"store version folder (default {version})")
        parser.add_argument("--subsample", type=int, default=1, metavar="K",
                            help="keep every K-th frame of training scenes (default 1; 5 = the GA-HF paper)")
        parser.add_argument("--images", default=["link"], nargs="+", metavar="MODE",
                            help="link (default) or copy the source images into samples/, or 'crop WxH': write "
                                 "the W x H band around the horizon of each image (e.g. crop 704x256)")
        parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
        parser.add_argument("--shard", default="0/1", help="convert scenes I, I+N, ... of the sorted plan (0 <= I < N)")
        parser.add_argument("--resume", action="store_true", help="keep finished scenes of an interrupted run")
        parser.add_argument("--skip-bad", action="store_true",
                            help="skip bad frames and list them in conversion_report.json instead of stopping")
        parser.add_argument("--follow-symlinks", action="store_true",
                            help="read source files through symbolic links that lead outside the dataset root "
                                 "(refused by default)")
        parser.add_argument("--quiet", action="store_true", help="no progress bar")
        if dataset in WITH_CALIBRATION:
            parser.add_argument("--calibration", type=Path, metavar="FILE",
                                help="fitted camera calibration (any calibkit format) for both hemispheres; default: "
                                     "the ideal 203 deg equidistant OCam model of the official code")
        parser.set_defaults(func=run, dataset=dataset)


def run(args) -> int:
    convert(args.dataset, args.source, args.out, version=args.version, subsample=args.subsample,
            images=" ".join(args.images), workers=args.workers, shard=args.shard, resume=args.resume,
            skip_bad=args.skip_bad, follow_symlinks=args.follow_symlinks, calibration=getattr(args, "calibration", None),
            progress=not args.quiet)
    return 0
