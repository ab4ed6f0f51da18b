"""The torch path: same numbers as numpy, float32 and float64, differentiable (gradcheck)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from calib_cameras import all_cameras

CAMERAS = all_cameras()
NAMES = ["kitti360_image_02_radial", "kitti360_image_03_full", "ocam_renmengqisheng_calib_fisheye",
         "kb_200deg", "ds_basalt", "eucm_wide", "pinhole_distorted", "ocam_equidistant_220"]


def sample_points(camera, count=64, seed=0):
    rng = np.random.default_rng(seed)
    pixels = np.stack([rng.uniform(0, camera.width - 1, count), rng.uniform(0, camera.height - 1, count)], 1)
    rays, valid = camera.unproject(pixels)
    return pixels[valid], rays[valid] * rng.uniform(1, 10, (int(valid.sum()), 1))


@pytest.mark.parametrize("name", NAMES)
def test_torch_matches_numpy(name):
    camera = CAMERAS[name]
    pixels, points = sample_points(camera)
    uv_np, valid_np = camera.project(points)
    uv_t, valid_t = camera.project(torch.from_numpy(points))
    assert uv_t.dtype == torch.float64
    np.testing.assert_array_equal(valid_t.numpy(), valid_np)
    np.testing.assert_allclose(uv_t.numpy(), uv_np, atol=1e-9)
    rays_t, valid_t = camera.unproject(torch.from_numpy(pixels).float())
    assert rays_t.dtype == torch.float32 and valid_t.all()
    rays_np, _ = camera.unproject(pixels)
    np.testing.assert_allclose(rays_t.numpy(), rays_np, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_project_and_unproject_are_differentiable(name):
    camera = CAMERAS[name]
    pixels, points = sample_points(camera, count=6, seed=1)
    points = torch.from_numpy(points).requires_grad_()
    pixels = torch.from_numpy(pixels).requires_grad_()
    assert torch.autograd.gradcheck(lambda p: camera.project(p)[0], (points,), eps=1e-6, atol=1e-5)
    assert torch.autograd.gradcheck(lambda q: camera.unproject(q)[0], (pixels,), eps=1e-6, atol=1e-5)
