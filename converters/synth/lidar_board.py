"""A LiDAR–camera calibration scene: a checkerboard held at random poses in front of a LiDAR + camera rig.

LiDAR frame: x forward, y left, z up, sensor at the origin; a ground plane ``GROUND_Z`` below it and a wall
``WALL_X`` ahead, so the board is one plane among several.  The board (board.py's frame and pattern, with its
white border) is ray cast with an HDL-64E-like pattern (64 beams, ``AZIMUTH_STEP_DEG``) and Gaussian range noise
along each beam; every camera renders it with board.py's renderer.  Output (``write_lidar_board_set``)::

    lidar/NNNNNN.bin     (N, 4) float32 x, y, z, reflectance
    image/NNNNNN.png     (one camera; a rig has image_1/, image_2/, ... and camera_1.json, ...)
    camera.json          calibkit.save_camera
    synthetic_ground_truth.json   camera_from_lidar (4x4) per camera, lidar_from_board per frame, pattern, square
"""
from __future__ import annotations

from pathlib import Path

import dataclasses

import cv2
import numpy as np

import calibkit
from calibkit.cli_support import UserError, parse_pattern
from converters.synth.geometry import invert_pose, pose_matrix, transform_points
from converters.synth.output import rounded, staging_folder, write_bytes, write_json, write_png

# open3d and the renderer (converters.synth.board, .lidar) are imported where used: they take seconds to import
# and calibkit's command line registers this command at every start.

GROUND_Z = -1.73               # m, ground plane below the LiDAR
WALL_X = 9.0                   # m, wall ahead of the LiDAR (facing it)
AZIMUTH_STEP_DEG = 0.2
RANGE_NOISE_M = 0.015
DROPOUT = 0.01
MIN_BOARD_RETURNS = 150
REFLECTANCE = {"ground": 0.15, "wall": 0.4, "white": 0.8, "black": 0.08}
DEFAULT_CAMERA_POSE = "0.25,0.05,-0.3,-93,2,-88"   # camera pose in the LiDAR frame (see --init of fit-extrinsics)


def board_outline(pattern, square) -> np.ndarray:
    """Corners ``(4, 3)`` of the physical board (checkered area plus white border) in the board frame."""
    from converters.synth.board import MARGIN_SQUARES

    cols, rows = pattern
    lo, hi = -1 - MARGIN_SQUARES, np.array([cols, rows]) + MARGIN_SQUARES
    return square * np.array([[lo, lo, 0], [hi[0], lo, 0], [hi[0], hi[1], 0], [lo, hi[1], 0]])


def _quad(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two triangles of a planar quadrilateral ``(4, 3)``: vertices (4, 3) float32, faces (2, 3) uint32."""
    return corners.astype(np.float32), np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


def _static_quads():
    ground = np.array([[-40, -40, GROUND_Z], [40, -40, GROUND_Z], [40, 40, GROUND_Z], [-40, 40, GROUND_Z]])
    wall = np.array([[WALL_X, -15, GROUND_Z], [WALL_X, 15, GROUND_Z], [WALL_X, 15, 3.0], [WALL_X, -15, 3.0]])
    return {"ground": ground, "wall": wall}


def beam_directions() -> np.ndarray:
    """Unit beam directions ``(B * C, 3)`` of the HDL-64E-like pattern, LiDAR frame."""
    from converters.synth.lidar import hdl64e_pattern

    columns = int(round(360 / AZIMUTH_STEP_DEG))
    pattern = hdl64e_pattern(scale=columns / 2083)
    return pattern.beam_geometry()[1].reshape(-1, 3)


def scan_board(lidar_from_board, pattern, square, rng, noise_m=RANGE_NOISE_M):
    """Ray-cast scan of the scene with the board at ``lidar_from_board`` (4, 4).

    Returns points ``(N, 3)``, reflectance ``(N,)`` and a mask ``(N,)`` of board returns."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    names = []
    quads = _static_quads()
    quads["board"] = transform_points(lidar_from_board, board_outline(pattern, square))
    for name, corners in quads.items():
        vertices, faces = _quad(corners)
        scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(faces))
        names.append(name)
    directions = beam_directions().astype(np.float32)
    rays = np.concatenate([np.zeros_like(directions), directions], 1)
    answer = scene.cast_rays(o3d.core.Tensor(rays))
    distance = answer["t_hit"].numpy().astype(np.float64)
    geometry = answer["geometry_ids"].numpy().astype(np.int64)
    keep = np.isfinite(distance) & (distance > 0.9) & (distance < 120.0) & (rng.random(len(distance)) > DROPOUT)
    distance, geometry, directions = distance[keep], geometry[keep], directions[keep].astype(np.float64)
    true_points = distance[:, None] * directions
    on_board = geometry == names.index("board")
    reflectance = np.where(geometry == names.index("ground"), REFLECTANCE["ground"], REFLECTANCE["wall"])
    board_xy = transform_points(invert_pose(lidar_from_board), true_points[on_board])[:, :2] / square
    cols, rows = pattern
    inside = (board_xy[:, 0] >= -1) & (board_xy[:, 0] <= cols) & (board_xy[:, 1] >= -1) & (board_xy[:, 1] <= rows)
    dark = inside & ((np.floor(board_xy[:, 0]) + np.floor(board_xy[:, 1])) % 2 == 0)
    reflectance[on_board] = np.where(dark, REFLECTANCE["black"], REFLECTANCE["white"])
    noisy = (distance + rng.normal(0.0, noise_m, len(distance)))[:, None] * directions
    reflectance = np.clip(reflectance + rng.normal(0, 0.01, len(reflectance)), 0, 1)
    return noisy, reflectance, on_board


def random_lidar_board_pose(camera_from_lidar, pattern, square, rng) -> np.ndarray:
    """``lidar_from_board`` (4, 4): board centre 1.2-2.6 m from the camera within 55 deg of its axis and inside the
    LiDAR's vertical field, facing the sensors, tilted up to 40 deg, turned up to 25 deg in its plane."""
    lidar_from_camera = invert_pose(camera_from_lidar)
    cols, rows = pattern
    for _ in range(1000):
        off_axis, around = np.radians(rng.uniform(0, 55)), rng.uniform(-np.pi, np.pi)
        ray = np.array([np.sin(off_axis) * np.cos(around), np.sin(off_axis) * np.sin(around), np.cos(off_axis)])
        centre = transform_points(lidar_from_camera, ray * rng.uniform(1.2, 2.6))
        elevation = np.degrees(np.arctan2(centre[2], np.hypot(centre[0], centre[1])))
        if -16 < elevation < -3 and centre[0] < WALL_X - 1.0:
            break
    else:
        raise RuntimeError("no board position inside both fields of view")
    towards = (lidar_from_camera[:3, 3] / 2 - centre)
    towards /= np.linalg.norm(towards)
    axis = np.cross(towards, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    tilt = np.radians(rng.uniform(10, 40))
    normal = -(towards * np.cos(tilt) + np.cross(axis, towards) * np.sin(tilt))   # away from the sensors
    up = np.array([0.0, 0.0, 1.0])
    x_axis = np.cross(normal, up)   # board rows run roughly horizontally
    x_axis /= np.linalg.norm(x_axis)
    turn = np.radians(rng.uniform(-25, 25))
    x_axis = x_axis * np.cos(turn) + np.cross(normal, x_axis) * np.sin(turn)
    rotation = np.stack([x_axis, np.cross(normal, x_axis), normal], 1)
    board_centre = np.array([(cols - 1) / 2, (rows - 1) / 2, 0.0]) * square
    return pose_matrix(rotation, centre - rotation @ board_centre)


def _board_clear(lidar_from_board, pattern, square) -> bool:
    """The whole board is above the ground (10 cm) and before the wall (0.5 m)."""
    outline = transform_points(lidar_from_board, board_outline(pattern, square))
    return bool(outline[:, 2].min() > GROUND_Z + 0.1 and outline[:, 0].max() < WALL_X - 0.5)


def render_view(camera, camera_from_board, pattern, square, rng, table):
    """board.py's rendering restricted to the board's neighbourhood in the image (a convex hull of the projected
    board, dilated), so that rays grazing the infinite board plane elsewhere are not supersampled; the rest of
    the image is the renderer's background.  Returns board.py's BoardView."""
    from converters.synth.board import BACKGROUND, BLUR_SIGMA, NOISE_STD, render_board

    outline = board_outline(pattern, square)
    weights = np.linspace(0, 1, 40)
    board = (outline[0] + weights[:, None, None] * (outline[1] - outline[0])
             + weights[None, :, None] * (outline[3] - outline[0])).reshape(-1, 3)
    pixels, valid = camera.project(transform_points(camera_from_board, board))
    mask = np.zeros(table.valid.shape, np.uint8)
    pixels = np.asarray(pixels)[np.asarray(valid)]
    if len(pixels) >= 3:
        hull = cv2.convexHull(np.round(pixels).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1)
        mask = cv2.dilate(mask, np.ones((21, 21), np.uint8))
    near = table.valid & mask.astype(bool)
    view = render_board(camera, camera_from_board, pattern, square, rng, dataclasses.replace(table, valid=near))
    background = cv2.GaussianBlur(np.full(near.shape, BACKGROUND, np.float32), (0, 0), BLUR_SIGMA)
    background += rng.normal(0, NOISE_STD, near.shape).astype(np.float32)
    background = np.clip(np.round(np.where(table.valid, background, 0.0)), 0, 255).astype(np.uint8)
    return dataclasses.replace(view, image=np.where(near, view.image, background))


def write_lidar_board_set(camera_files, out, poses: int, pattern=(7, 5), square: float = 0.1, seed: int = 0,
                          camera_poses=None, noise_m: float = RANGE_NOISE_M) -> None:
    """Write ``poses`` frames of the calibration scene into ``out`` (must not exist or be empty).

    ``camera_files``: one calibration file per camera; ``camera_poses``: (4, 4) ``T_camera<-lidar`` per camera.
    Each board is fully seen by at least one camera and gets ``MIN_BOARD_RETURNS`` LiDAR returns."""
    cameras = [calibkit.load_camera(file) for file in camera_files]
    tables = [calibkit.ray_table(camera) for camera in cameras]
    rig = len(cameras) > 1
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x11DA2]))
    frames = []
    with staging_folder(out) as staging:
        for index in range(poses):
            for _ in range(200):
                holder = int(rng.integers(len(cameras)))
                lidar_from_board = random_lidar_board_pose(camera_poses[holder], pattern, square, rng)
                if not _board_clear(lidar_from_board, pattern, square):
                    continue
                points, reflectance, on_board = scan_board(lidar_from_board, pattern, square, rng, noise_m)
                if on_board.sum() < MIN_BOARD_RETURNS:
                    continue
                views = [render_view(camera, pose @ lidar_from_board, pattern, square, rng, table)
                         for camera, pose, table in zip(cameras, camera_poses, tables)]
                if views[holder].visible.all():
                    break
            else:
                raise RuntimeError("could not place a board seen by a camera and the LiDAR")
            name = f"{index:06d}"
            records = np.concatenate([points, reflectance[:, None]], 1).astype("<f4")
            write_bytes(staging / "lidar" / f"{name}.bin", records.tobytes())
            for number, view in enumerate(views, 1):
                folder = f"image_{number}" if rig else "image"
                write_png(staging / folder / f"{name}.png", np.repeat(view.image[..., None], 3, -1))
            frames.append({"frame": name, "lidar_from_board": rounded(lidar_from_board, 9),
                           "board_returns": int(on_board.sum()),
                           "fully_visible": [bool(view.visible.all()) for view in views]})
        records = []
        for number, (camera, pose) in enumerate(zip(cameras, camera_poses), 1):
            file = f"camera_{number}.json" if rig else "camera.json"
            calibkit.save_camera(camera, staging / file)
            records.append({"camera": file, "images": f"image_{number}" if rig else "image",
                            "camera_from_lidar": rounded(pose, 12)})
        write_json(staging / "synthetic_ground_truth.json", {
            "camera_from_lidar": records[0]["camera_from_lidar"], "cameras": records, "pattern": list(pattern),
            "square": square, "seed": seed, "range_noise_m": noise_m, "ground_z": GROUND_Z, "wall_x": WALL_X,
            "board_outline": rounded(board_outline(pattern, square)), "frames": frames,
            "conventions": "p_camera = camera_from_lidar p_lidar; board frame of converters.synth.board; "
                           "LiDAR x forward, y left, z up"}, indent=1)


def _synth_lidar_board(args) -> None:
    from calibkit.extrinsics.commands import parse_init

    if args.poses < 1 or args.square <= 0 or args.noise < 0:
        raise UserError("--poses must be at least 1, --square positive and --noise not negative")
    poses = args.camera_pose or [DEFAULT_CAMERA_POSE] * (len(args.file) == 1)
    if len(poses) != len(args.file):
        raise UserError(f"--camera-pose: give one per camera ({len(args.file)} cameras, {len(poses)} given)")
    write_lidar_board_set(args.file, Path(args.out), args.poses, parse_pattern(args.pattern), args.square,
                          args.seed, [parse_init(text) for text in poses], args.noise)
    print(f"wrote {args.poses} LiDAR + camera board frames and synthetic_ground_truth.json to {args.out}")


def add_command(commands) -> None:
    """Register ``synth-lidar-board`` on calibkit's subparsers."""
    sub = commands.add_parser("synth-lidar-board", help="simulate a LiDAR-camera board calibration set",
                              description=__doc__.splitlines()[0])
    sub.set_defaults(handler=_synth_lidar_board)
    sub.add_argument("out", help="output folder (lidar/, image/, camera.json, synthetic_ground_truth.json)")
    sub.add_argument("--camera", dest="file", nargs="+", required=True,
                     help="camera calibration file(s); several = a rig")
    sub.add_argument("--camera-pose", action="append", metavar="x,y,z,roll,pitch,yaw",
                     help=f"camera pose in the LiDAR frame, once per camera (default {DEFAULT_CAMERA_POSE})")
    sub.add_argument("--poses", type=int, required=True, help="number of board poses (frames)")
    sub.add_argument("--pattern", default="7x5", help="inner corners COLSxROWS (default 7x5)")
    sub.add_argument("--square", type=float, default=0.1, help="square size in metres (default 0.1)")
    sub.add_argument("--noise", type=float, default=RANGE_NOISE_M, help="LiDAR range noise sigma, metres")
    sub.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
