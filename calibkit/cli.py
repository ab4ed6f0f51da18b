"""``calibkit`` command line: inspect, project, unproject and convert camera calibrations."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from calibkit.board_effects import Effects, apply_to_board_set, check_effects
from calibkit.cli_support import ArgumentParser, UserError, atomic_write_bytes, one_line, parse_pattern, run_cli
from calibkit.dur360bev_fill import add_command as add_fill_dur360bev_command
from calibkit.extrinsics.commands import add_commands as add_extrinsics_commands
from calibkit.fit.commands import add_commands as add_fit_commands
from calibkit.io import load_camera, save_camera
from converters.synth.lidar_board import add_command as add_synth_lidar_board_command

MODEL_CHOICES = ("mei", "ocam", "kb", "ds", "eucm", "pinhole")
MAX_OCAM_ORDER = 12     # --order: a taylor polynomial of at most this degree (OCamCalib's is 4)


def _read_array(path: str, columns: int) -> np.ndarray:
    """A float array of shape (..., columns) from a .npy file (never unpickled)."""
    try:
        array = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except EOFError:
        raise UserError(f"{path}: not a readable .npy array (empty file)") from None
    except (OSError, ValueError) as error:
        raise UserError(f"{path}: not a readable .npy array ({one_line(error)})") from None
    real = np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
    if array.ndim < 1 or array.shape[-1] != columns or not real:
        raise UserError(f"{path}: expected a numeric array of shape (..., {columns}) of real numbers, got "
                        f"{array.shape} {array.dtype}")
    if not array.size:
        raise UserError(f"{path}: the array holds no rows")
    return array.astype(np.float64)


def _write_array(path: str, array: np.ndarray) -> None:
    import io

    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    atomic_write_bytes(path, buffer.getvalue())


def _info(args) -> None:
    camera = load_camera(args.file, tangential=not args.radial_only)
    description = camera.to_dict()
    uv, valid = camera.project(np.array([0.0, 0.0, 1.0]))
    description["principal_point_px"] = [float(uv[0]), float(uv[1])] if valid else None
    from calibkit.convert import sample_field_of_view

    _, rays = sample_field_of_view(camera, grid=128)
    description["field_of_view_deg"] = float(2 * np.degrees(np.arccos(np.min(rays[:, 2])))) if len(rays) else 0.0
    print(json.dumps(description, indent=2))


def _map_file(args, source: str, columns: int, method: str, noun: str) -> None:
    """Apply ``camera.project`` or ``camera.unproject`` to the rows of a .npy file and save the result."""
    camera = load_camera(args.file, tangential=not args.radial_only)
    values, valid = getattr(camera, method)(_read_array(source, columns))
    _write_array(args.out, values)
    print(f"{int(np.sum(valid))} of {valid.size} {noun} map validly; invalid entries are NaN in {args.out}")


def _project(args) -> None:
    _map_file(args, args.points, 3, "project", "points")


def _unproject(args) -> None:
    _map_file(args, args.pixels, 2, "unproject", "pixels")


def _convert_model(args) -> None:
    from calibkit.convert import convert_model

    if not 2 <= args.order <= MAX_OCAM_ORDER:
        raise UserError(f"--order: expected 2..{MAX_OCAM_ORDER}, got {args.order}")
    if args.fov is not None and not 0 < args.fov <= 360:
        raise UserError(f"--fov: expected a full field of view in (0, 360] degrees, got {args.fov}")
    camera = load_camera(args.file, tangential=not args.radial_only)
    fitted, report = convert_model(camera, args.to, order=args.order, fov_deg=args.fov)
    save_camera(fitted, args.out)
    print(f"{camera.model} -> {fitted.model}: {report.summary()}")
    print(f"wrote {args.out}")


def _synth_board(args) -> None:
    from converters.synth.board import write_board_set

    if args.views < 1 or not 0 < args.square < math.inf:
        raise UserError(f"--views must be at least 1 and --square a positive finite size, got {args.views} and "
                        f"{args.square}")
    effects = Effects(args.blur, args.vignetting, args.uneven_light, args.noise, args.jpeg, args.circle)
    if check_effects(effects):
        raise UserError(check_effects(effects))
    write_board_set(args.file, Path(args.out), args.views, parse_pattern(args.pattern), args.square, args.seed,
                    dual_fisheye=args.dual_fisheye)
    if effects.any():
        apply_to_board_set(Path(args.out), effects, args.seed)
    print(f"wrote {args.views} board views and synthetic_ground_truth.json to {args.out}")


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="calibkit", description="Fisheye camera models, ray tables and calibration.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)

    def command(name, handler, help_text):
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(handler=handler)
        sub.add_argument("file", help="calibration file: KITTI-360/camodocal YAML, OCamCalib calib_results.txt, "
                                      "or the project's .json/.yaml")
        sub.add_argument("--radial-only", action="store_true",
                         help="MEI: ignore p1, p2 as the official KITTI-360 code does")
        return sub

    command("info", _info, "print the model, parameters, principal point and field of view as JSON")
    sub = command("project", _project, "project camera-frame points (N..., 3) of a .npy file to pixels")
    sub.add_argument("points", help=".npy array (..., 3) of points in the camera frame (x right, y down, z fwd)")
    sub.add_argument("out", help=".npy output (..., 2) of pixels (u = column, v = row); NaN where invalid")
    sub = command("unproject", _unproject, "unproject pixels (..., 2) of a .npy file to unit rays")
    sub.add_argument("pixels", help=".npy array (..., 2) of pixels (u = column, v = row)")
    sub.add_argument("out", help=".npy output (..., 3) of unit rays; NaN where invalid")
    sub = command("convert-model", _convert_model, "least-squares refit of the calibration as another model")
    sub.add_argument("--to", required=True, choices=MODEL_CHOICES, help="target model")
    sub.add_argument("--order", type=int, default=4, help="OCam taylor order (default 4: five coefficients)")
    sub.add_argument("--fov", type=float, help="fit only rays inside this full field of view in degrees")
    sub.add_argument("out", help="output calibration (.json, .yaml, or .txt for OCam)")
    sub = command("synth-board", _synth_board, "render a synthetic checkerboard image set through the camera")
    sub.add_argument("out", help="output folder (images view_NNN.png and synthetic_ground_truth.json)")
    sub.add_argument("--views", type=int, required=True, help="number of board views")
    sub.add_argument("--pattern", required=True, help="inner corners COLSxROWS (OpenCV's convention), e.g. 9x6")
    sub.add_argument("--square", type=float, required=True, help="square size in metres")
    sub.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    sub.add_argument("--dual-fisheye", action="store_true",
                     help="Dur360BEV-style 2:1 frames holding two back-to-back lenses, each half rotated by 90 deg")
    effects = sub.add_argument_group("real-photo effects (calibkit.board_effects; deterministic for a --seed)")
    effects.add_argument("--blur", type=float, default=0.0, help="Gaussian lens blur sigma in px")
    effects.add_argument("--vignetting", type=float, default=0.0,
                         help="brightness lost at the image-circle edge, 0-1 (gain 1 - v r^2)")
    effects.add_argument("--uneven-light", type=float, default=0.0,
                         help="relative brightness change of a linear ramp in a random direction per view, 0-1")
    effects.add_argument("--noise", type=float, default=0.0, help="sensor noise standard deviation, grey levels")
    effects.add_argument("--jpeg", type=int, default=0, help="JPEG round trip at this quality, 1-100")
    effects.add_argument("--circle", type=float, default=0.0,
                         help="black outside an image circle of this radius (share of half the lens image's side), "
                              "so boards near the edge are cut")
    add_fit_commands(commands)
    add_extrinsics_commands(commands)
    add_synth_lidar_board_command(commands)
    add_fill_dur360bev_command(commands)
    return parser


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.handler(args)
    return 0


def main(argv=None) -> int:
    return run_cli("calibkit", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
