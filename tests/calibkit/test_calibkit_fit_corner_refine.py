"""Model-based corner refinement against the simulator's true corner projections."""
from __future__ import annotations

import numpy as np
import pytest

import calibkit
from calibkit.fit.corner_refine import refine_corners, tangent_frames
from calibkit.fit.corners import detect_corners
from converters.synth import board as synth

PATTERN, SQUARE = (9, 6), 0.04


@pytest.fixture(scope="module")
def renders():
    """Three boards through a 203° 480 px lens (Dur360BEV-like), with the simulator's exact corners."""
    lens = calibkit.OCam.equidistant(480, 480, 203.0)
    table = calibkit.ray_table(lens)
    rng = np.random.default_rng(21)
    views = []
    while len(views) < 3:
        pose = synth.random_board_pose(lens, table, PATTERN, SQUARE, rng)
        view = synth.render_board(lens, pose, PATTERN, SQUARE, rng, table)
        detected = detect_corners(view.image, PATTERN, lens)
        if view.visible.all() and detected.corners is not None:
            views.append((view.image, detected.corners, view.corners))
    return lens, views


def rms(errors):
    return float(np.sqrt(np.mean(np.sum(np.concatenate(errors) ** 2, axis=1))))


def test_tangent_frames_are_rotations_about_each_ray():
    rays = np.random.default_rng(0).normal(size=(50, 3))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    frames = tangent_frames(rays)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", frames, frames), np.broadcast_to(np.eye(3), (50, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(frames[:, :, 2], rays, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)


@pytest.mark.parametrize("model_error", [False, True])
def test_refinement_is_several_times_closer_to_the_true_corners(renders, model_error):
    """cornerSubPix is biased by ~0.07 px on these small curved squares; the saddle fit on the rectified
    neighbourhood gets to ~0.01 px, also through a model that is 0.5 px / 1 % off (its error cancels)."""
    lens, views = renders
    model = lens.replace(xc=lens.xc + 0.5, yc=lens.yc - 0.3, ss=(lens.ss[0] * 1.01, *lens.ss[1:])) \
        if model_error else lens
    before = [detected - truth for _, detected, truth in views]
    after = [refine_corners(image, detected, PATTERN, model) - truth for image, detected, truth in views]
    assert rms(before) > 0.04, rms(before)
    assert rms(after) < 0.02 and rms(after) < rms(before) / 3, (rms(before), rms(after))
    assert np.max(np.linalg.norm(np.concatenate(after), axis=1)) < 0.08
