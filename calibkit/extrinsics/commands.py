"""``calibkit fit-extrinsics``: LiDAR–camera extrinsics ``T_camera<-lidar`` for one camera or a rig, any model.

Writes ``OUT/extrinsics.json`` (per camera the 4x4 matrix, translation + quaternion w, x, y, z, standard
deviations and per-frame consistency), ``OUT/report.html`` and overlay PNGs (LiDAR points coloured by range on
the image).  ``--init x,y,z,roll,pitch,yaw`` is the camera's pose in the LiDAR frame (``T_lidar<-camera``, metres
and degrees, ``R = Rz(yaw) Ry(pitch) Rx(roll)``; camera axes x right, y down, z forward), one per camera.  Scans and
images pair by file stem, or with ``--timestamps`` by each folder's ``timestamps.txt`` (``--max-offset-ms``).
"""
from __future__ import annotations

import importlib
import json
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.cli_support import UserError, atomic_write_bytes, atomic_write_text, parse_pattern
from calibkit.extrinsics.frames import pair_frames, read_image, read_scan
from calibkit.extrinsics.overlay import draw_overlay
from calibkit.extrinsics.problem import CONVENTION, CameraInput, ExtrinsicRequest
from calibkit.extrinsics.report import write_report
from calibkit.extrinsics.rigid import matrix, to_record
from calibkit.extrinsics.time_pairing import pair_by_time
from calibkit.io import load_camera

METHODS = {"correspondences": "calibkit.extrinsics.correspondences", "board": "calibkit.extrinsics.board",
           "targetless": "calibkit.extrinsics.targetless"}
MAX_OVERLAYS = 4


def parse_init(text: str) -> np.ndarray:
    """``x,y,z,roll,pitch,yaw`` (camera pose in the LiDAR frame) -> 4x4 ``T_camera<-lidar``."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not np.all(np.isfinite(values)):
        raise UserError(f"--init: expected six numbers x,y,z,roll,pitch,yaw (metres, degrees), got {text!r}")
    rotation = Rotation.from_euler("ZYX", values[5:2:-1], degrees=True).as_matrix()
    return np.linalg.inv(matrix(rotation, np.array(values[:3])))


def _cameras(args) -> tuple[CameraInput, ...]:
    inits = args.init or []
    if inits and len(inits) != len(args.camera):
        raise UserError(f"--init: give one per camera ({len(args.camera)} cameras, {len(inits)} --init values)")
    cameras = []
    for index, file in enumerate(args.camera):
        model = load_camera(file, tangential=not args.radial_only)
        initial = parse_init(inits[index]) if inits else None
        cameras.append(CameraInput(Path(file).stem if len(args.camera) == 1 else f"{index + 1}_{Path(file).stem}",
                                   str(file), model, initial))
    return tuple(cameras)


def _image_sets(args, count: int) -> list[list[str]]:
    """``--images`` per camera: one camera takes every path; a rig takes one folder per camera, in order."""
    if not args.images:
        return []
    if count == 1:
        return [args.images]
    if len(args.images) != count:
        raise UserError(f"--images: a rig of {count} cameras needs one image folder per camera, in camera order "
                        f"({len(args.images)} given)")
    return [[path] for path in args.images]


def _request(args) -> ExtrinsicRequest:
    cameras = _cameras(args)
    image_sets = _image_sets(args, len(cameras))
    frames, notes = (), []
    if args.lidar or image_sets:
        if not (args.lidar and image_sets):
            raise UserError("--lidar and --images: give both scans and images (they pair by file name or, with "
                            "--timestamps, by time)")
        if args.timestamps:
            frames, notes = pair_by_time(args.lidar, image_sets, args.max_offset_ms / 1e3)
        else:
            frames = pair_frames(args.lidar, image_sets)
    return ExtrinsicRequest(cameras, tuple(frames), tuple(args.pairs or ()),
                            parse_pattern(args.pattern) if args.pattern else None, args.square,
                            objective=args.objective, notes=tuple(notes))


def _write_overlays(out: Path, request: ExtrinsicRequest, results) -> list[str]:
    names = []
    if not request.frames:
        return names
    chosen = sorted(set(np.linspace(0, len(request.frames) - 1, min(MAX_OVERLAYS, len(request.frames))).astype(int)))
    for index in chosen:
        frame = request.frames[index]
        points = read_scan(frame.scan).points
        for camera, result, image_path in zip(request.cameras, results, frame.images):
            image = read_image(image_path, camera.model)
            canvas = draw_overlay(image, camera.model, result.camera_from_lidar, points)
            ok, encoded = cv2.imencode(".png", canvas)
            name = f"overlay_{camera.name}_{frame.name}.png"
            atomic_write_bytes(out / name, encoded.tobytes())
            names.append(name)
    return names


def _document(args, request, results) -> dict:
    cameras = []
    for camera, result in zip(request.cameras, results):
        cameras.append({
            "name": camera.name, "file": camera.file,
            "camera_from_lidar": to_record(result.camera_from_lidar),
            "lidar_from_camera": to_record(np.linalg.inv(result.camera_from_lidar)),
            "rotation_std_deg": np.asarray(result.rotation_std_deg).tolist(),
            "translation_std_m": np.asarray(result.translation_std_m).tolist(),
            "residual_rms": float(result.residual_rms), "residual_unit": result.residual_unit,
            "per_frame": result.per_frame, "notes": result.notes,
        })
    document = {"method": args.method, "convention": CONVENTION, "frames": len(request.frames), "cameras": cameras}
    if len(cameras) == 1:  # a single camera's transform also at the top level
        document.update({key: cameras[0][key] for key in ("camera_from_lidar", "lidar_from_camera")})
    document["notes"] = list(request.notes) + [f"{c['name']}: {note}" for c in cameras for note in c["notes"]]
    return document


def _fit_extrinsics(args) -> None:
    request = _request(args)
    solver = importlib.import_module(METHODS[args.method])
    results = solver.solve(request)
    out = Path(args.out)
    overlays = _write_overlays(out, request, results)
    document = _document(args, request, results)
    write_report(out / "report.html", document, overlays)
    atomic_write_text(out / "extrinsics.json", json.dumps(document, indent=2) + "\n")
    for camera in document["cameras"]:
        print(f"{camera['name']}: residual RMS {camera['residual_rms']:.4g} {camera['residual_unit']}; rotation std "
              f"{max(camera['rotation_std_deg']):.4f} deg, translation std "
              f"{100 * max(camera['translation_std_m']):.2f} cm")
    for note in document["notes"]:
        print(f"note: {note}")
    print(f"wrote {out / 'extrinsics.json'} and {out / 'report.html'}")


def add_commands(commands) -> None:
    """Register ``fit-extrinsics`` on calibkit's subparsers."""
    sub = commands.add_parser("fit-extrinsics", help="LiDAR-camera extrinsics (T_camera<-lidar)",
                              description=__doc__.splitlines()[0])
    sub.set_defaults(handler=_fit_extrinsics)
    sub.add_argument("--camera", required=True, nargs="+", help="camera calibration file(s); several = a rig")
    sub.add_argument("--method", choices=tuple(METHODS), default="correspondences", help="estimation method")
    sub.add_argument("--lidar", nargs="+", metavar="SCANS", help="scan files or folders (.bin, .npy, .pcd, .ply)")
    sub.add_argument("--images", nargs="+", metavar="IMAGES",
                     help="image files or folders paired with the scans by file name (a rig: one folder per camera)")
    sub.add_argument("--timestamps", action="store_true",
                     help="pair scans and images by the timestamps.txt of each folder (KITTI-360, Dur360BEV layout) "
                          "instead of by file name")
    sub.add_argument("--max-offset-ms", type=float, default=50.0,
                     help="--timestamps: largest scan-image time offset that pairs (default 50 ms)")
    sub.add_argument("--pairs", nargs="+", metavar="PAIRS.json",
                     help='correspondences, one file per camera: {"pairs": [{"pixel": [u, v], "lidar": [x, y, z]}]}')
    sub.add_argument("--init", action="append", metavar="x,y,z,roll,pitch,yaw",
                     help="starting camera pose in the LiDAR frame (metres, degrees); repeat once per camera; "
                          "write --init=-1,... when the first value is negative")
    sub.add_argument("--pattern", help="board inner corners COLSxROWS (board method)")
    sub.add_argument("--square", type=float, help="board square size in metres (board method)")
    sub.add_argument("--objective", choices=("edges", "mi"), default="edges", help="targetless objective")
    sub.add_argument("--radial-only", action="store_true", help="MEI: ignore p1, p2 (KITTI-360 convention)")
    sub.add_argument("--out", required=True, help="output folder")
