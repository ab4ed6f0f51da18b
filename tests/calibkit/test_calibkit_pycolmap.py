"""Kannala–Brandt and EUCM against pycolmap's OPENCV_FISHEYE and EUCM models inside pycolmap's valid domain."""
from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from calibkit import EUCM, DoubleSphere, KannalaBrandt


def front_rays(count, max_angle_deg, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.uniform(np.cos(np.radians(max_angle_deg)), 1.0, count)
    azimuth = rng.uniform(-np.pi, np.pi, count)
    return np.stack([np.sqrt(1 - z * z) * np.cos(azimuth), np.sqrt(1 - z * z) * np.sin(azimuth), z], axis=1)


@pytest.mark.parametrize("ours, colmap_model, params", [
    (KannalaBrandt(300.0, 301.0, 640.0, 480.0, 0.01, -0.002, 0.0005, -0.0001, 1280, 960), "OPENCV_FISHEYE",
     [300.0, 301.0, 640.0, 480.0, 0.01, -0.002, 0.0005, -0.0001]),
    (EUCM(300.0, 302.0, 640.0, 480.0, 0.6, 1.1, 1280, 960), "EUCM", [300.0, 302.0, 640.0, 480.0, 0.6, 1.1]),
], ids=["kb", "eucm"])
def test_matches_pycolmap(ours, colmap_model, params):
    colmap = pycolmap.Camera(model=colmap_model, width=1280, height=960, params=params)
    rays = front_rays(3000, 85.0)
    uv, valid = ours.project(rays * 4.0)
    assert valid.all()
    np.testing.assert_allclose(uv, colmap.img_from_cam(rays * 4.0), rtol=0, atol=1e-6)
    back, valid = ours.unproject(uv)
    assert valid.all()
    np.testing.assert_allclose(back, colmap.cam_ray_from_img(uv), rtol=0, atol=1e-6)


def test_wide_models_unproject_where_pycolmap_eucm_returns_nan():
    """The pixel of a 100° ray (f = 300, 1280 x 960, alpha = 0.6, beta = 1.1): pycolmap gives NaN."""
    angle = np.radians(100.0)
    ray = np.array([np.sin(angle), 0.0, np.cos(angle)])
    for camera in (EUCM(300.0, 300.0, 640.0, 480.0, 0.6, 1.1, 1280, 960),
                   DoubleSphere(300.0, 300.0, 640.0, 480.0, 0.2, 0.6, 1280, 960)):
        uv, valid = camera.project(ray)
        assert valid
        back, valid = camera.unproject(uv)
        assert valid
        np.testing.assert_allclose(back, ray, atol=1e-12)
    colmap = pycolmap.Camera(model="EUCM", width=1280, height=960, params=[300.0, 300.0, 640.0, 480.0, 0.6, 1.1])
    uv, _ = EUCM(300.0, 300.0, 640.0, 480.0, 0.6, 1.1, 1280, 960).project(ray)
    assert np.isnan(colmap.cam_ray_from_img(uv[None])).any()
