"""OCam joint refinement: block Jacobian against scipy, the roll gauge in closed form, other camera families as
ground truth, a noise sweep, few views and the report when no lens explains the corners."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import approx_fprime
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.fit.jacobian import block_jacobian
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.ocam_refine import _pixel_residuals
from test_calibkit_fit_ocam import board, observe


@pytest.fixture(scope="module")
def lens():
    return calibkit.OCam.equidistant(1024, 768, 220.0, radius=380, cx=515.7, cy=390.2)


def ray_errors_deg(truth, fitted, pixels):
    """Angles (deg) between the true and fitted rays of ``pixels`` (N, 2), no alignment of the frames."""
    true, _ = truth.unproject(pixels)
    back, valid = fitted.unproject(pixels)
    assert valid.all()
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(true, back), axis=1), np.sum(true * back, axis=1)))


def test_block_jacobian_matches_dense_finite_differences(lens):
    rng = np.random.default_rng(3)
    points = board()
    pixels = observe(lens, points, 4, rng)
    fit = fit_ocam(points, pixels + rng.normal(0, 0.3, pixels.shape), 1024, 768)
    vector = np.concatenate([[fit.camera.xc, fit.camera.yc, fit.camera.c, fit.camera.d, fit.camera.ss[0]],
                             np.array(fit.camera.ss[2:]) * 500.0 ** np.arange(2, 5)] +
                            [np.concatenate([Rotation.from_matrix(r).as_rotvec(), t])
                             for r, t in zip(fit.rotations, fit.translations)])

    def residual(x):
        return _pixel_residuals(x, 4, points, pixels)

    sparse = block_jacobian(residual, vector, 8, 6).toarray()
    dense = approx_fprime(vector, residual, np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(vector)))
    assert np.abs(sparse).sum(0).min() > 0
    np.testing.assert_allclose(sparse, dense, atol=1e-5 * np.abs(dense).max())
    views, rows = 4, 2 * len(points)  # a view's rows carry no other view's pose
    for view in range(views):
        other = np.delete(np.arange(views), view)
        columns = (8 + 6 * other[:, None] + np.arange(6)).ravel()
        assert not sparse[view * rows:(view + 1) * rows, columns].any()


def test_asymmetric_stretch_is_recovered_as_its_symmetric_polar_factor(lens):
    """Noise-free corners of a lens with d != e: the fit is the closed-form symmetric equivalent A = S Q (polar
    decomposition, normalised S[1, 1] = 1), with a centre and rays that need no roll to match after rotating by Q."""
    truth = lens.replace(c=1.002, d=0.004, e=-0.003)
    points = board()
    pixels = observe(truth, points, 8, np.random.default_rng(4))
    fit = fit_ocam(points, pixels, 1024, 768, loss="linear")
    stretch = np.array([[truth.c, truth.d], [truth.e, 1.0]])
    u, s, vt = np.linalg.svd(stretch)
    symmetric = u @ np.diag(s) @ u.T
    symmetric /= symmetric[1, 1]
    assert fit.camera.d == fit.camera.e
    np.testing.assert_allclose([fit.camera.c, fit.camera.d], [symmetric[0, 0], symmetric[0, 1]], atol=1e-6)
    np.testing.assert_allclose([fit.camera.xc, fit.camera.yc], [truth.xc, truth.yc], atol=1e-4)
    assert fit.rms_px < 1e-4
    std = dict(zip(fit.parameter_names, fit.parameter_std))
    assert std["d=e"] < 1e-3, "the roll gauge no longer makes the stretch indeterminate"


@pytest.mark.parametrize("name, truth, square, max_angle, order4_rms, order6_rms", [
    ("mei", calibkit.load_camera(calibkit.rig.kitti360_calibration_dir() / "image_02.yaml", tangential=False),
     0.08, 95, 0.4, 0.05),
    ("kb", calibkit.KannalaBrandt(300, 300, 401.2, 398.7, 0.02, -0.01, 0.003, -0.0005, width=800, height=800),
     0.04, 85, 0.05, 0.005),
    ("ds", calibkit.DoubleSphere(250, 250, 399.1, 402.3, -0.2, 0.6, width=800, height=800), 0.04, 95, 0.05, 0.005),
])
def test_ocam_approximates_other_camera_families(name, truth, square, max_angle, order4_rms, order6_rms):
    """Noise-free corners of MEI (KITTI-360 image_02), Kannala-Brandt and Double Sphere lenses: the OCam model
    error (RMS at the corners, ray error over the observed field) shrinks with the taylor order."""
    points = board(8, 6, square)
    pixels = observe(truth, points, 10, np.random.default_rng(0), max_angle_deg=max_angle)
    errors = {}
    for order in (4, 6):
        fit = fit_ocam(points, pixels, truth.width, truth.height, order=order, loss="linear")
        rays = ray_errors_deg(truth, fit.camera, pixels.reshape(-1, 2))
        errors[order] = fit.rms_px, rays.max()
        print(f"{name} order {order}: model error {fit.rms_px:.4f} px RMS, {rays.max():.4f} deg max")
    assert errors[4][0] < order4_rms and errors[6][0] < order6_rms
    assert errors[6][0] < 0.3 * errors[4][0] and errors[6][1] < 0.5 * errors[4][1]
    assert errors[6][1] < 0.05


@pytest.mark.parametrize("sigma", [0.1, 0.3, 1.0])
def test_noise_sweep_reaches_the_floor_and_the_predicted_precision(lens, sigma):
    rng = np.random.default_rng(int(sigma * 10))
    points = board(8, 6)
    clean = observe(lens, points, 12, rng)
    fit = fit_ocam(points, clean + rng.normal(0, sigma, clean.shape), 1024, 768)
    dof = clean.size - (8 + 6 * len(clean))
    assert abs(fit.rms_px / (sigma * np.sqrt(dof / (clean.size / 2))) - 1) < 0.06
    std = dict(zip(fit.parameter_names, fit.parameter_std))
    error = np.array([fit.camera.xc - lens.xc, fit.camera.yc - lens.yc]) / np.array([std["xc"], std["yc"]])
    assert np.all(np.abs(error) < 4), error  # the covariance predicts the centre's error
    assert std["xc"] < 3 * sigma and std["yc"] < 3 * sigma  # not vacuous: small boards, 12 views


def test_three_views_are_enough(lens):
    rng = np.random.default_rng(6)
    points = board(8, 6)
    clean = observe(lens, points, 3, rng)
    fit = fit_ocam(points, clean + rng.normal(0, 0.1, clean.shape), 1024, 768)
    assert fit.converged and np.all(np.isfinite(fit.parameter_std))
    assert ray_errors_deg(lens, fit.camera, clean.reshape(-1, 2)).max() < 0.2


def test_corners_no_lens_explains_are_reported(lens):
    points = board()
    pixels = observe(lens, points, 4, np.random.default_rng(7))
    shuffled = pixels[:, np.random.default_rng(8).permutation(len(points))]
    with pytest.raises(calibkit.CalibrationError, match=r"^corners: the OCam fit .* is no valid lens for them.*"
                                                        r"linear start was also invalid.*--pattern"):
        fit_ocam(points, shuffled, 1024, 768)
