"""``convertkit synth kitti360|dur360bev|fisheye3dod OUT --frames N --seed S [--scale F] [--motion-distortion]``."""
from __future__ import annotations

import importlib
from pathlib import Path

from calibkit.cli_support import UserError
from converters.synth.output import staging_folder


# dataset -> module with ``write(root, n_frames, seed, scale, progress)``
WRITERS = {"kitti360": "converters.synth.kitti360", "dur360bev": "converters.synth.dur360bev",
           "fisheye3dod": "converters.synth.fisheye3dod"}
DATASETS = tuple(WRITERS)
MAX_FRAMES = 100_000


def register(subparsers) -> None:
    parser = subparsers.add_parser("synth", help="write a synthetic replica of a dataset in its native layout",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("dataset", choices=DATASETS)
    parser.add_argument("out", type=Path, help="output folder (must not exist or be empty)")
    parser.add_argument("--frames", type=int, required=True, help="number of frames")
    parser.add_argument("--seed", type=int, required=True, help="random seed (same seed -> identical files)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="image size and LiDAR azimuth resolution factor (default 1 = native)")
    parser.add_argument("--motion-distortion", action="store_true",
                        help="kitti360 only: raw velodyne scans distorted by the ego motion during the sweep "
                             "(facing forward at the frame time, as the devkit's curl assumes)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    if not 1 <= args.frames <= MAX_FRAMES:
        raise UserError(f"--frames: expected 1..{MAX_FRAMES}, got {args.frames}")
    if not 0.05 <= args.scale <= 1.0:
        raise UserError(f"--scale: expected a factor in [0.05, 1], got {args.scale}")
    if args.seed < 0:
        raise UserError(f"--seed: expected a non-negative integer, got {args.seed}")
    if args.motion_distortion and args.dataset != "kitti360":
        raise UserError("--motion-distortion: only for kitti360")
    options = {"motion_distortion": True} if args.motion_distortion else {}
    writer = importlib.import_module(WRITERS[args.dataset])
    with staging_folder(args.out) as root:
        writer.write(root, args.frames, args.seed, args.scale, progress=not args.quiet, **options)
    return 0
