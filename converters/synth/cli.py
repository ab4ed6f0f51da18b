"""``convertkit synth kitti360|dur360bev|fisheye3dod OUT --frames N --seed S [--scale F] [--motion-distortion]``."""
from __future__ import annotations

from pathlib import Path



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
    from converters.api import synthesize

    synthesize(args.dataset, args.out, frames=args.frames, seed=args.seed, scale=args.scale,
               motion_distortion=args.motion_distortion, progress=not args.quiet)
    return 0
