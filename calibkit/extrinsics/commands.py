"""``calibkit fit-extrinsics``: LiDAR–camera extrinsics (the correspondence method; board and targetless methods
are not available yet)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from calibkit.cli_support import UserError, atomic_write_text
from calibkit.io import load_camera

METHODS = ("correspondences",)


def read_pairs(path: str):
    """``{"pairs": [{"pixel": [u, v], "lidar": [x, y, z]}, ...]}`` -> pixels (N, 2), points (N, 3)."""
    try:
        document = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such pairs file") from None
    except (OSError, json.JSONDecodeError) as error:
        raise UserError(f"{path}: not a readable JSON file ({error})") from None
    pairs = document.get("pairs") if isinstance(document, dict) else None
    if not isinstance(pairs, list):
        raise UserError(f"{path}: pairs: expected a list of {{'pixel': [u, v], 'lidar': [x, y, z]}}")
    pixels, points = [], []
    for index, pair in enumerate(pairs):
        try:
            pixel = [float(value) for value in pair["pixel"]]
            point = [float(value) for value in pair["lidar"]]
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{path}: pairs[{index}]: needs numeric 'pixel' [u, v] and 'lidar' [x, y, z]") from None
        if len(pixel) != 2 or len(point) != 3 or not np.all(np.isfinite(pixel + point)):
            raise UserError(f"{path}: pairs[{index}]: expected 2 pixel and 3 lidar finite numbers")
        pixels.append(pixel)
        points.append(point)
    return np.array(pixels).reshape(-1, 2), np.array(points).reshape(-1, 3)


def _fit_extrinsics(args) -> None:
    from calibkit.extrinsics.correspondences import fit_correspondences
    from calibkit.extrinsics.rigid import to_record

    camera = load_camera(args.camera, tangential=not args.radial_only)
    if args.pairs is None:
        raise UserError("--pairs: the correspondences method needs a PAIRS.json file")
    pixels, points = read_pairs(args.pairs)
    bearings, valid = camera.unproject(pixels)
    if not valid.all():
        bad = int(np.nonzero(~valid)[0][0])
        raise UserError(f"{args.pairs}: pairs[{bad}]: pixel {pixels[bad].tolist()} lies outside the camera model")
    fit = fit_correspondences(bearings, points)
    document = {
        "method": args.method, "camera": str(args.camera), "pairs": len(points),
        "camera_from_lidar": to_record(fit.camera_from_lidar),
        "lidar_from_camera": to_record(np.linalg.inv(fit.camera_from_lidar)),
        "rms_angle_deg": fit.rms_angle_deg, "rotation_std_deg": fit.rotation_std_deg.tolist(),
        "translation_std_m": fit.translation_std_m.tolist(), "per_pair_angle_deg": fit.per_pair_angle_deg.tolist(),
        "convention": "p_camera = T_camera<-lidar p_lidar; camera frame x right, y down, z forward",
    }
    out = Path(args.out)
    atomic_write_text(out / "extrinsics.json", json.dumps(document, indent=2) + "\n")
    print(f"{len(points)} pairs: RMS {fit.rms_angle_deg:.4f} deg; rotation std "
          f"{np.max(fit.rotation_std_deg):.4f} deg, translation std {100 * np.max(fit.translation_std_m):.2f} cm")
    print(f"wrote {out / 'extrinsics.json'}")


def add_commands(commands) -> None:
    """Register ``fit-extrinsics`` on calibkit's subparsers."""
    sub = commands.add_parser("fit-extrinsics", help="LiDAR-camera extrinsics (T_camera<-lidar)",
                              description="LiDAR-camera extrinsics (T_camera<-lidar) on bearing vectors, any model")
    sub.set_defaults(handler=_fit_extrinsics)
    sub.add_argument("--camera", required=True, help="camera calibration file")
    sub.add_argument("--method", choices=METHODS, default="correspondences", help="estimation method")
    sub.add_argument("--pairs", help='JSON {"pairs": [{"pixel": [u, v], "lidar": [x, y, z]}, ...]}')
    sub.add_argument("--radial-only", action="store_true", help="MEI: ignore p1, p2 (KITTI-360 convention)")
    sub.add_argument("--out", required=True, help="output folder for extrinsics.json")
