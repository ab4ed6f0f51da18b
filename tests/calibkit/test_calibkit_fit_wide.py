"""A 220° lens over its whole field of view: OCam fit and full-range inverse polynomial against the simulator."""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.fit.corners import board_points
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.pipeline import full_range_invpol, invpol_is_monotonic
from converters.synth import board as synth

PATTERN, SQUARE, FOV = (9, 6), 0.04, 220.0
CORNER_NOISE_PX = 0.0075  # per axis: the 0.011 px RMS of model-refined corners on renders (bench/fit_ocam.py)


def max_ray_error_deg(truth, fitted, fov_deg) -> float:
    """Largest angle between true and fitted rays of the same pixels up to fov/2, after the best roll."""
    angles = np.radians(np.linspace(0, fov_deg / 2, 45))
    rays = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)]
                     for a in angles for b in np.linspace(-np.pi, np.pi, 24, endpoint=False)])
    uv, valid = truth.project(rays)
    back, ok = fitted.unproject(uv)
    assert valid.all() and ok.all()

    def errors(roll):
        rolled = back @ Rotation.from_rotvec([0, 0, roll]).as_matrix().T
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(rolled, rays), axis=1), np.sum(rolled * rays, 1)))

    roll = minimize_scalar(lambda r: np.mean(errors(r) ** 2), bounds=(-0.05, 0.05), method="bounded").x
    return float(errors(roll).max())


def test_220_degree_lens_rays_and_invpol_over_the_whole_field_of_view():
    """18 simulator board poses (whole boards, up to the image edge) through a 220° 640 px equidistant lens with
    refined-corner noise: rays within 0.03° up to 110° off-axis (0.011° here, 0.006-0.017° over seeds 0-5; 0.013°
    end to end on renders, bench/fit_ocam.py --fov 220), and invpol monotonic and within 0.01 px of the exact
    projection there."""
    truth = calibkit.OCam.equidistant(640, 640, FOV, cx=321.4, cy=318.7)
    board = board_points(PATTERN, SQUARE)
    table = calibkit.ray_table(truth, resize=(160, 160))
    rng = np.random.default_rng(0)
    views = []
    while len(views) < 18:
        pose = synth.random_board_pose(truth, table, PATTERN, SQUARE, rng)
        uv, valid = truth.project(board @ pose[:3, :3].T + pose[:3, 3])
        if valid.all() and np.all((uv > 5) & (uv < 635)):
            views.append(uv + rng.normal(0, CORNER_NOISE_PX, uv.shape))
    pixels = np.array(views)
    fit = fit_ocam(board, pixels, 640, 640, order=4)
    camera = full_range_invpol(fit.camera, FOV, pixels)
    assert max_ray_error_deg(truth, camera, FOV) < 0.03
    edge = np.radians(np.linspace(0, FOV / 2, 200))
    rays = np.stack([np.sin(edge), np.zeros_like(edge), np.cos(edge)], 1)
    exact, valid = camera.project(rays)
    assert valid.all() and np.max(np.abs(camera.project_invpol(rays)[0] - exact)) < 0.01
    x, y = camera._sensor_from_pixel(exact[-1, 0], exact[-1, 1])
    assert invpol_is_monotonic(camera, float(np.hypot(x, y)))
