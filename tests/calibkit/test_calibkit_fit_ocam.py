"""OCam calibration from noisy synthetic corners of a 220° lens: no initial guess, noise-floor residuals."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.fit.ocam import fit_ocam


def board(cols=7, rows=5, square=0.04):
    j, i = np.mgrid[0:rows, 0:cols]
    return np.stack([i.ravel() * square, j.ravel() * square, np.zeros(rows * cols)], axis=1)


def observe(camera, points, views, rng, max_angle_deg=100.0):
    """Corner pixels of ``views`` random board poses 0.25–0.6 m away, up to ``max_angle_deg`` off-axis."""
    out = []
    while len(out) < views:
        angle, azimuth = np.radians(rng.uniform(0, max_angle_deg)), rng.uniform(-np.pi, np.pi)
        direction = np.array([np.sin(angle) * np.cos(azimuth), np.sin(angle) * np.sin(azimuth), np.cos(angle)])
        normal = Rotation.from_rotvec(rng.normal(0, 0.4, 3)).apply(-direction)
        x_axis = np.cross([0.3, 1.0, 0.2], normal)
        x_axis /= np.linalg.norm(x_axis)
        rotation = np.stack([x_axis, np.cross(normal, x_axis), normal], axis=1)
        uv, valid = camera.project((points - points.mean(0)) @ rotation.T + direction * rng.uniform(0.25, 0.6))
        inside = (uv[:, 0] > 0) & (uv[:, 0] < camera.width - 1) & (uv[:, 1] > 0) & (uv[:, 1] < camera.height - 1)
        if valid.all() and inside.all():
            out.append(uv)
    return np.array(out)


@pytest.fixture(scope="module")
def lens_220():
    truth = calibkit.OCam.equidistant(1024, 768, 220.0, radius=380, cx=515.7, cy=390.2)
    return truth.replace(c=1.0008, d=0.0006, e=-0.0004)


def test_fit_reaches_the_noise_floor_without_a_guess(lens_220):
    """15 views of an 8 x 6 board, 0.3 px noise per axis (the reference measurement's set-up, docs/cameras.md §4.3)."""
    rng = np.random.default_rng(0)
    points = board(8, 6)
    clean = observe(lens_220, points, 15, rng)
    sigma = 0.3
    fit = fit_ocam(points, clean + rng.normal(0, sigma, clean.shape), 1024, 768)
    dof = clean.size - (9 + 6 * len(clean))
    expected = sigma * np.sqrt(2 * dof / clean.size)  # training RMS at the noise floor
    assert abs(fit.rms_px / expected - 1) < 0.05, (fit.rms_px, expected)
    assert abs(fit.camera.xc - lens_220.xc) < 0.5 and abs(fit.camera.yc - lens_220.yc) < 0.5
    assert fit.camera.invpol, "an inverse polynomial is fitted for the written file"
    assert fit.per_view_rms_px.shape == (15,) and np.all(np.isfinite(fit.parameter_std))
    # Rays agree over the field of view the boards covered, up to a rotation about the optical axis: the
    # antisymmetric part of the stretch (d - e) trades exactly against rolling every board pose.
    rays = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)]
                     for a in np.radians(np.linspace(0, 95, 20)) for b in np.linspace(-np.pi, np.pi, 12)])
    uv_true, _ = lens_220.project(rays)
    back, valid = fit.camera.unproject(uv_true)
    assert valid.all()

    def angles(roll):
        rolled = back @ Rotation.from_rotvec([0, 0, roll]).as_matrix().T
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(rolled, rays), axis=1), np.sum(rolled * rays, axis=1)))

    roll = minimize_scalar(lambda r: np.mean(angles(r) ** 2), bounds=(-0.02, 0.02), method="bounded").x
    assert np.median(angles(roll)) < 0.1


def test_noise_free_corners_are_fitted_exactly(lens_220):
    rng = np.random.default_rng(1)
    points = board()
    clean = observe(lens_220, points, 8, rng)
    fit = fit_ocam(points, clean, 1024, 768, loss="linear")
    assert fit.rms_px < 1e-3
    np.testing.assert_allclose([fit.camera.xc, fit.camera.yc], [lens_220.xc, lens_220.yc], atol=0.01)


def test_too_few_views_is_a_clear_error(lens_220):
    points = board()
    with pytest.raises(calibkit.CalibrationError, match="2 usable views found, at least 3"):
        fit_ocam(points, observe(lens_220, points, 2, np.random.default_rng(2)), 1024, 768)
