"""``convertkit render STORE --sample TOKEN --out PNG [--version NAME]``: one sample drawn through each camera's true
lens model: its LiDAR points (coloured by range) and boxes (edges sampled and projected, so curved on a fisheye) on
every camera image, beside the LiDAR bird's-eye view (x forward up the page, y left). The devkit's own renders use
the pinhole approximation (docs/ecosystem.md §4). Only a store that ``convertkit check`` calls valid is read.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from calibkit.boxes import box_corners, edge_polylines
from calibkit.cli_support import UserError, atomic_write_bytes
from calibkit.store_camera import store_camera
from converters.infos import SampleFrames, StoreIndex, checked_tables

MAX_RANGE_M = 60.0
BEV_HALF_RANGE_M = 50.0


def register(subparsers) -> None:
    parser = subparsers.add_parser("render", help="draw one sample through the cameras' true lens models",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path, help="store root (dataroot)")
    parser.add_argument("--sample", required=True, help="sample token")
    parser.add_argument("--out", required=True, type=Path, help="PNG")
    parser.add_argument("--version", help="version folder (default: the only one)")
    parser.set_defaults(func=run)


def read_scan(path: Path) -> np.ndarray:
    """``(N, 3)`` LiDAR-frame points of a store scan (5 float32 per point)."""
    return np.fromfile(path, dtype=np.float32).reshape(-1, 5)[:, :3].astype(np.float64)


def class_colours(classes: list[str]) -> dict[str, tuple]:
    from matplotlib import colormaps

    palette = colormaps["tab10"]
    return {name: palette(k % 10) for k, name in enumerate(classes)}


def draw_camera(axis, store: Path, reading, points: np.ndarray, frames: SampleFrames, colours: dict):
    """One camera image with the points and boxes of the sample; returns the scatter (for the colour bar)."""
    import cv2

    image = cv2.imread(str(store / reading.record["filename"]), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{store / reading.record['filename']}: image missing or unreadable")
    camera, offset = store_camera(reading.calibrated["camera_model"], reading.record["filename"])
    cam_from_lidar = np.linalg.inv(reading.sensor2lidar)
    height, width = image.shape[:2]
    axis.imshow(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    in_camera = points @ cam_from_lidar[:3, :3].T + cam_from_lidar[:3, 3]
    uv, valid = camera.project(in_camera)
    uv = np.asarray(uv) - np.asarray(offset, dtype=np.float64)
    inside = np.asarray(valid) & (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    scatter = axis.scatter(uv[inside, 0], uv[inside, 1], c=np.linalg.norm(points[inside], axis=1), s=0.6,
                           cmap="viridis", vmin=0.0, vmax=MAX_RANGE_M, alpha=0.6, linewidths=0)
    for box, name in zip(frames.boxes.boxes, frames.boxes.names):
        for line in edge_polylines(camera, cam_from_lidar, box, offset):
            axis.plot(line[:, 0], line[:, 1], color=colours[name], linewidth=1.2)
    axis.set_xlim(0, width)
    axis.set_ylim(height, 0)
    axis.set_title(f"{reading.record['filename'].split('/')[1]} ({reading.calibrated['camera_model'].get('model')} "
                   "model)", fontsize=10)
    axis.set_xlabel("u (px)")
    axis.set_ylabel("v (px)")
    return scatter


def draw_bev(axis, points: np.ndarray, frames: SampleFrames, colours: dict) -> None:
    near = np.all(np.abs(points[:, :2]) < BEV_HALF_RANGE_M, axis=1)
    axis.scatter(points[near, 1], points[near, 0], s=0.2, c="0.45", linewidths=0)
    drawn = set()
    for box, name in zip(frames.boxes.boxes, frames.boxes.names):
        ring = box_corners(box)[[0, 1, 5, 4, 0], :2]  # top face
        axis.plot(ring[:, 1], ring[:, 0], color=colours[name], linewidth=1.2, label=None if name in drawn else name)
        drawn.add(name)
    axis.set_xlim(BEV_HALF_RANGE_M, -BEV_HALF_RANGE_M)  # y to the left, as seen from above
    axis.set_ylim(-BEV_HALF_RANGE_M, BEV_HALF_RANGE_M)
    axis.set_aspect("equal")
    axis.set_xlabel("y (m, left)")
    axis.set_ylabel("x (m, forward)")
    axis.set_title("LIDAR_TOP (bird's-eye view)", fontsize=10)
    if drawn:
        axis.legend(loc="upper right", fontsize=7, framealpha=0.8)


def render(store: Path, token: str, version: str | None = None) -> bytes:
    """PNG bytes of one sample of a checked store."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    folder, t = checked_tables(store, version)
    samples = {s["token"]: s for s in t["sample"]}
    if token not in samples:
        raise UserError(f"--sample: {token!r} is not a sample of {folder / 'sample.json'}")
    frames = StoreIndex(t).frames(samples[token], sweeps=0)
    points = read_scan(store / frames.lidar.record["filename"])
    colours = class_colours([c["name"] for c in t["category"]])
    figure, axes = plt.subplots(1, len(frames.cameras) + 1, figsize=(5.2 * (len(frames.cameras) + 1), 5.4),
                                layout="constrained")
    scatter = None
    for axis, reading in zip(axes, frames.cameras.values()):
        scatter = draw_camera(axis, store, reading, points, frames, colours)
    draw_bev(axes[-1], points, frames, colours)
    if scatter is not None:
        figure.colorbar(scatter, ax=list(axes[:-1]), label="LiDAR range (m)", shrink=0.8)
    scene = {s["token"]: s["name"] for s in t["scene"]}[samples[token]["scene_token"]]
    figure.suptitle(f"{scene}, sample {token}: {len(frames.boxes.names)} boxes, {len(points)} LiDAR points")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    plt.close(figure)
    return buffer.getvalue()


def run(args) -> int:
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out: {args.out}: expected a .png file (the figure is a PNG)")
    atomic_write_bytes(args.out, render(args.store, args.sample, args.version))
    print(f"{args.out}: sample {args.sample}")
    return 0
