"""Board renders: ground-truth corners against sub-pixel corner refinement on the rendered image."""
from __future__ import annotations

import json

import calibkit
import cv2
import numpy as np
import pytest

from calibkit.fit.corner_refine import refine_corners
from converters.synth.board import random_board_pose, render_board, write_board_set


def test_rendered_corners_coincide_with_projected_ground_truth():
    camera = calibkit.OCam.equidistant(500, 500, 200.0)
    table = calibkit.ray_table(camera)
    rng = np.random.default_rng(2)
    errors = []
    for _ in range(3):
        view = render_board(camera, random_board_pose(camera, table, (7, 5), 0.04, rng), (7, 5), 0.04, rng, table)
        truth = view.corners[view.visible].astype(np.float32)
        start = truth + rng.uniform(-0.6, 0.6, truth.shape).astype(np.float32)
        refined = cv2.cornerSubPix(view.image, start.reshape(-1, 1, 2), (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
        errors += list(refined.reshape(-1, 2) - truth)
    errors = np.array(errors)
    assert len(errors) >= 40
    # The rendering is unbiased to < 0.05 px; single corners scatter by the image noise (sigma 1.5 grey levels).
    assert np.all(np.abs(np.median(errors, axis=0)) < 0.05)
    assert np.median(np.linalg.norm(errors, axis=1)) < 0.1


def test_every_corner_within_five_hundredths_of_a_pixel_under_saddle_refinement():
    """calibkit's model-based refinement (a blurred-saddle fit, which models the image noise rather than following
    it) puts every rendered corner of whole boards within 0.05 px of its projected ground truth."""
    camera = calibkit.OCam.equidistant(500, 500, 200.0)
    table = calibkit.ray_table(camera)
    rng = np.random.default_rng(2)
    errors = []
    while len(errors) < 3 * 35:
        view = render_board(camera, random_board_pose(camera, table, (7, 5), 0.04, rng), (7, 5), 0.04, rng, table)
        if view.visible.all():
            start = view.corners + rng.uniform(-0.3, 0.3, view.corners.shape)
            errors += list(np.linalg.norm(refine_corners(view.image, start, (7, 5), camera) - view.corners, axis=1))
    assert np.max(errors) < 0.05


def _corner_spacing(corners, pattern):
    """Per inner corner ``(rows * cols,)``: pixel distance to its nearest visible grid neighbour (inf: none)."""
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    spacing = np.full((rows, cols), np.inf)
    for axis in (0, 1):
        step = np.nan_to_num(np.linalg.norm(np.diff(grid, axis=axis), axis=-1), nan=np.inf)
        before, after = [(0, 0), (0, 0)], [(0, 0), (0, 0)]
        before[axis], after[axis] = (1, 0), (0, 1)
        spacing = np.fmin(spacing, np.fmin(np.pad(step, before, constant_values=np.inf),
                                           np.pad(step, after, constant_values=np.inf)))
    return spacing.reshape(-1)


@pytest.mark.parametrize("camera, min_spacing", [
    (calibkit.Pinhole(fx=400, fy=400, cx=319.5, cy=239.5, width=640, height=480), 24.0),
    (calibkit.OCam.equidistant(800, 800, 200.0), 14.0),
])
def test_noise_free_corners_are_unbiased_to_a_hundredth_of_a_pixel(camera, min_spacing):
    """Pixel centres at integer coordinates: a half-pixel convention error would show as a 0.5 px bias."""
    table = calibkit.ray_table(camera)
    rng = np.random.default_rng(2)
    errors = []
    for _ in range(4):
        view = render_board(camera, random_board_pose(camera, table, (7, 5), 0.04, rng), (7, 5), 0.04, rng, table,
                            noise_std=0.0)
        keep = view.visible & (_corner_spacing(view.corners, (7, 5)) >= min_spacing)  # one corner per window
        truth = view.corners[keep].astype(np.float32)
        start = truth + rng.uniform(-0.6, 0.6, truth.shape).astype(np.float32)
        refined = cv2.cornerSubPix(view.image, start.reshape(-1, 1, 2), (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-5))
        errors += list(refined.reshape(-1, 2) - truth)
    errors = np.array(errors).reshape(-1, 2)
    assert len(errors) >= 40
    assert np.all(np.abs(errors.mean(axis=0)) < 0.01)
    assert np.median(np.linalg.norm(errors, axis=1)) < 0.05


def test_board_set_files(tmp_path):
    camera = calibkit.OCam.equidistant(200, 200, 200.0)
    calibkit.save_camera(camera, tmp_path / "lens.json")
    write_board_set(tmp_path / "lens.json", tmp_path / "boards", 2, (5, 4), 0.05, seed=1, dual_fisheye=True)
    truth = json.loads((tmp_path / "boards" / "synthetic_ground_truth.json").read_text())
    image = cv2.imread(str(tmp_path / "boards" / truth["views"][0]["file"]))
    assert image.shape[:2] == (200, 400) and len(truth["views"]) == 2
    assert len(truth["views"][0]["corners"]["front"]) == 20
