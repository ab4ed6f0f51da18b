"""Figures of trained models (matplotlib, Agg): DA-WCM's mean spatial map (paper Fig. 4) and fisheye views with
projected boxes beside the BEV (Fig. 5). BEV panels put ego x (forward) up and y (left) to the left."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from calibkit.boxes import box_corners, edge_polylines
from calibkit.cli_support import UserError, atomic_write_bytes
from fusion.geometry.grids import CartesianGrid

GROUND_TRUTH_COLOUR, PREDICTION_COLOUR = "limegreen", "red"  # the same in the images and the BEV


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot

    return pyplot


def _save(figure, path) -> None:
    """The figure as an image file of its suffix's format (PNG without one), written atomically."""
    path = Path(path)
    image_format = path.suffix[1:].lower() or "png"
    if image_format not in figure.canvas.get_supported_filetypes():
        raise UserError(f"{path}: unknown image format {path.suffix!r} (use .png, .pdf, .svg or .jpg)")
    buffer = io.BytesIO()
    figure.savefig(buffer, format=image_format, dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buffer.getvalue())


def _bev_axes(axis, grid: CartesianGrid) -> None:
    axis.set_xlim(grid.y1, grid.y0)  # +y (left) on the left
    axis.set_ylim(grid.x0, grid.x1)
    axis.set_xlabel("y (m, left)")
    axis.set_ylabel("x (m, forward)")
    axis.set_aspect("equal")


def attention_figure(mean_map: np.ndarray, grid: CartesianGrid, title: str, path) -> None:
    """``mean_map [ny, nx]`` (rows y, columns x) drawn in the ego BEV."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(6, 5.5))
    image = axis.imshow(np.asarray(mean_map).T, origin="lower", extent=(grid.y0, grid.y1, grid.x0, grid.x1),
                        cmap="gray", vmin=0.0, vmax=1.0)
    _bev_axes(axis, grid)
    axis.set_title(title)
    figure.colorbar(image, ax=axis, label="$M_s$")
    _save(figure, path)
    plt.close(figure)


def _draw_projected(axis, camera, ego_to_camera: np.ndarray, boxes: np.ndarray, colour: str) -> None:
    """Box edges through the camera's true model (curved on a fisheye)."""
    for box in np.asarray(boxes, dtype=np.float64).reshape(-1, 9):
        for line in edge_polylines(camera, ego_to_camera, box):
            axis.plot(line[:, 0], line[:, 1], color=colour, linewidth=1)


def _draw_bev_boxes(axis, boxes: np.ndarray, colour: str, label: str) -> None:
    for k, corners in enumerate(box_corners(np.asarray(boxes, dtype=np.float64).reshape(-1, 9))):
        ring = corners[[0, 1, 5, 4, 0], :2]  # top face
        axis.plot(ring[:, 1], ring[:, 0], color=colour, linewidth=1.2, label=label if k == 0 else None)
        front = corners[[0, 1], :2].mean(0)
        axis.plot([corners[:, 1].mean(), front[1]], [corners[:, 0].mean(), front[0]], color=colour, linewidth=1.2)


def scene_figure(views: list[tuple[str, np.ndarray, object, np.ndarray]], points: np.ndarray, grid: CartesianGrid,
                 ground_truth: np.ndarray, predicted: np.ndarray, title: str, path) -> None:
    """Fisheye images with ground truth (green) and predictions (red) projected by each camera's true model (box
    edges sampled and projected, so curved), and the BEV with the LiDAR points.

    Args:
        views: ``(channel, RGB image [H, W, 3], calibkit camera, cam_to_ego [4, 4])`` per camera.
        points: ``[P, >=3]`` ego points; boxes ``[M, 9]`` / ``[K, 9]`` in the ego frame.
    """
    plt = _pyplot()
    figure, axes = plt.subplots(1, len(views) + 1, figsize=(5 * (len(views) + 1), 5))
    for axis, (channel, image, camera, cam_to_ego) in zip(axes, views):
        axis.imshow(image)
        ego_to_camera = np.linalg.inv(cam_to_ego)
        _draw_projected(axis, camera, ego_to_camera, ground_truth, GROUND_TRUTH_COLOUR)
        _draw_projected(axis, camera, ego_to_camera, predicted, PREDICTION_COLOUR)
        axis.set_xlim(0, image.shape[1])
        axis.set_ylim(image.shape[0], 0)
        axis.set_title(channel)
        axis.axis("off")
    bev = axes[-1]
    bev.scatter(points[:, 1], points[:, 0], s=0.3, c="0.4")
    _draw_bev_boxes(bev, ground_truth, GROUND_TRUTH_COLOUR, "ground truth")
    _draw_bev_boxes(bev, predicted, PREDICTION_COLOUR, "prediction")
    _bev_axes(bev, grid)
    bev.legend(loc="upper right", fontsize=8)
    figure.suptitle(title)
    _save(figure, path)
    plt.close(figure)
