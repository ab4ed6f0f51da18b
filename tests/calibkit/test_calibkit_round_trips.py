"""project(unproject(uv)) == uv over the whole valid image and unproject(project(X)) parallel to X, every model."""
from __future__ import annotations

import numpy as np
import pytest

from calib_cameras import all_cameras

CAMERAS = all_cameras()


def image_pixels(camera, step):
    """Every ``step``-th pixel centre plus the complete image border."""
    u = np.unique(np.r_[np.arange(0, camera.width, step), camera.width - 1]).astype(float)
    v = np.unique(np.r_[np.arange(0, camera.height, step), camera.height - 1]).astype(float)
    grid = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    border = np.concatenate([np.stack([np.arange(camera.width), np.full(camera.width, edge)], 1)
                             for edge in (0, camera.height - 1)] +
                            [np.stack([np.full(camera.height, edge), np.arange(camera.height)], 1)
                             for edge in (0, camera.width - 1)]).astype(float)
    return np.concatenate([grid, border])


def sphere_rays(count, seed=0):
    rng = np.random.default_rng(seed)
    rays = rng.normal(size=(count, 3))
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


@pytest.mark.parametrize("name", CAMERAS)
def test_pixel_round_trip_over_the_valid_image(name):
    camera = CAMERAS[name]
    pixels = image_pixels(camera, step=max(1, min(camera.width, camera.height) // 200))
    rays, valid = camera.unproject(pixels)
    assert valid.mean() > 0.5, "most of the image is inside the model's domain"
    back, back_valid = camera.project(rays[valid])
    assert back_valid.all()
    np.testing.assert_allclose(back, pixels[valid], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(rays[valid], axis=1), 1.0, atol=1e-12)
    assert np.isnan(rays[~valid]).all()


@pytest.mark.parametrize("name", CAMERAS)
def test_ray_round_trip_on_the_sphere(name):
    camera = CAMERAS[name]
    rays = sphere_rays(20000)
    uv, valid = camera.project(rays * 7.5)
    back, back_valid = camera.unproject(uv[valid])
    assert back_valid.all()
    angle = np.arctan2(np.linalg.norm(np.cross(back, rays[valid]), axis=1), np.sum(back * rays[valid], axis=1))
    assert angle.max() < 1e-9
    assert np.isnan(uv[~valid]).all()


BEYOND_90 = [name for name in CAMERAS if name.startswith(("kitti360", "kb_", "ds_", "eucm_", "ocam_equidistant"))]


@pytest.mark.parametrize("name", BEYOND_90)
def test_rays_beyond_90_degrees_keep_the_sign_of_z(name):
    camera = CAMERAS[name]
    rays = sphere_rays(20000, seed=3)
    behind = rays[rays[:, 2] < -0.05]
    uv, valid = camera.project(behind)
    assert valid.sum() > 50, "the lens images rays beyond 95° off-axis"
    back, _ = camera.unproject(uv[valid])
    assert np.all(back[:, 2] < 0)


def test_pinhole_rejects_rays_behind_and_never_mirrors():
    camera = CAMERAS["pinhole_distorted"]
    uv, valid = camera.project(np.array([[0.1, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert not valid.any() and np.isnan(uv).all()


def test_kannala_brandt_does_not_mirror_a_100_degree_ray():
    """cv2.fisheye maps a 100° ray to u ≈ 221 (mirrored); the equidistant value is 640 + 300 * 1.745."""
    from calibkit import KannalaBrandt

    camera = KannalaBrandt(300.0, 300.0, 640.0, 480.0, 0, 0, 0, 0, 1280, 960)
    angle = np.radians(100.0)
    uv, valid = camera.project(np.array([np.sin(angle), 0.0, np.cos(angle)]))
    assert valid
    np.testing.assert_allclose(uv, [640 + 300 * angle, 480.0], atol=1e-9)
