"""Flip / rotation warps of the network input: every feature pixel's ray is the ray of the source pixel it shows."""
import math

import numpy as np
import pytest
import torch

import calibkit
from fusion.geometry.image_warp import flip_rotate, warp_image
from fusion.geometry.rays import feature_ray_table, warped_feature_rays

CROP = (0, 446, 1400, 509)  # a 2.75:1 band around the horizon (KITTI-360 image_02)
INPUT = (176, 64)
STRIDE = 16


@pytest.fixture(scope="module")
def camera():
    return calibkit.default_rig()["image_02"].camera


def test_unwarped_and_flipped_tables_are_calibkits(camera):
    rays, valid = feature_ray_table(camera, camera.size, CROP, INPUT, STRIDE)
    same, same_valid = warped_feature_rays(camera, camera.size, CROP, INPUT, STRIDE, flip_rotate(INPUT, False, 0.0))
    torch.testing.assert_close(same, rays, atol=1e-6, rtol=0)
    assert torch.equal(same_valid, valid)
    mirrored, _ = warped_feature_rays(camera, camera.size, CROP, INPUT, STRIDE, flip_rotate(INPUT, True, 0.0))
    torch.testing.assert_close(mirrored, rays.flip(1), atol=1e-6, rtol=0)
    # a half turn maps feature centres onto feature centres: rows and columns both reversed
    turned, turned_valid = warped_feature_rays(camera, camera.size, CROP, INPUT, STRIDE,
                                               flip_rotate(INPUT, False, math.pi))
    torch.testing.assert_close(turned, rays.flip(0).flip(1), atol=1e-6, rtol=0)
    assert turned_valid.all()


@pytest.mark.parametrize("flip", [False, True])
def test_turned_rays_are_those_of_the_sampled_source_pixels(camera, flip):
    angle = 0.4
    rays, valid = warped_feature_rays(camera, camera.size, CROP, INPUT, STRIDE, flip_rotate(INPUT, flip, angle))
    # closed form: output pixel p shows the pre-turn pixel c + R(-angle)(p - c), mirrored if flipped, whose raw-image
    # pixel follows the resize rule c' = (c + 0.5) s - 0.5 and the crop offset
    j, i = np.meshgrid(np.arange(INPUT[0] // STRIDE), np.arange(INPUT[1] // STRIDE))
    px, py = (j + 0.5) * STRIDE - 0.5, (i + 0.5) * STRIDE - 0.5
    cx, cy = (INPUT[0] - 1) / 2, (INPUT[1] - 1) / 2
    qx = cx + math.cos(angle) * (px - cx) + math.sin(angle) * (py - cy)
    qy = cy - math.sin(angle) * (px - cx) + math.cos(angle) * (py - cy)
    if flip:
        qx = INPUT[0] - 1 - qx
    u = (qx + 0.5) * CROP[2] / INPUT[0] - 0.5 + CROP[0]
    v = (qy + 0.5) * CROP[3] / INPUT[1] - 0.5 + CROP[1]
    expected, _ = camera.unproject(np.stack([u, v], -1))
    inside = (qx >= -0.5) & (qx <= INPUT[0] - 0.5) & (qy >= -0.5) & (qy <= INPUT[1] - 0.5)
    assert 0 < (~inside).sum() < inside.sum()  # the turn leaves black corners, and they are not used
    assert np.array_equal(valid.numpy(), inside)
    np.testing.assert_allclose(rays.numpy()[inside], expected[inside], atol=1e-6)


@pytest.mark.parametrize("flip", [False, True])
def test_image_content_moves_where_the_warp_says(flip):
    """A bright spot at input pixel q shows up at the output pixel p with ``warp @ p = q``."""
    warp = flip_rotate(INPUT, flip, -0.3)
    q = np.array([120.3, 20.6])
    rows, cols = np.indices(INPUT[::-1])
    image = np.exp(-((cols - q[0]) ** 2 + (rows - q[1]) ** 2) / (2 * 2.0 ** 2)).astype(np.float32)[..., None]
    out = warp_image(np.repeat(image, 3, axis=2), warp)[..., 0]
    found = np.array([(out * cols).sum(), (out * rows).sum()]) / out.sum()
    expected = np.linalg.solve(warp, [*q, 1.0])[:2]
    np.testing.assert_allclose(found, expected, atol=0.05)
