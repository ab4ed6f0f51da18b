"""Feature-level ray tables through calibkit on the real KITTI-360 rig, and the camera stream fed by them."""
import math

import numpy as np
import pytest
import torch

import calibkit
from fusion.batch import Batch
from fusion.configs import build_config
from fusion.geometry.grids import PolarGrid
from fusion.geometry.rays import feature_ray_table, feature_size, pinhole_approximation, z_depth_rays
from fusion.models.detector import Detector
from fusion_testing import synthetic_batch

CROP = (0, 446, 1400, 509)  # a 2.75:1 band around the horizon, like the paper's 704x256 crop
INPUT = (176, 64)


@pytest.fixture(scope="module")
def rig():
    return calibkit.default_rig()


def test_feature_rays_are_the_feature_pixel_centres(rig):
    camera = rig["image_02"].camera
    rays, valid = feature_ray_table(camera, camera.size, CROP, INPUT, 16)
    assert rays.shape == (4, 11, 3) and valid.shape == (4, 11) and valid.all()
    torch.testing.assert_close(rays.norm(dim=-1), torch.ones(4, 11), atol=1e-6, rtol=0)
    # feature pixel (i, j) centre: input pixel (j + 0.5) * 16 - 0.5, then back through the resize and the crop
    j, i = np.meshgrid(np.arange(11), np.arange(4))
    u_in, v_in = (j + 0.5) * 16 - 0.5, (i + 0.5) * 16 - 0.5
    u = (u_in + 0.5) * CROP[2] / INPUT[0] - 0.5 + CROP[0]
    v = (v_in + 0.5) * CROP[3] / INPUT[1] - 0.5 + CROP[1]
    expected, _ = camera.unproject(np.stack([u, v], -1))
    np.testing.assert_allclose(rays.numpy(), expected, atol=1e-6)


def test_feature_size_needs_whole_stride():
    assert feature_size((704, 256), 16) == (44, 16)
    with pytest.raises(ValueError):
        feature_size((700, 256), 16)


def test_pinhole_approximation_of_mei_is_gamma_over_one_plus_xi(rig):
    camera = rig["image_02"].camera
    pinhole = pinhole_approximation(camera)
    assert pinhole.fx == pytest.approx(camera.gamma1 / (1 + camera.xi), rel=1e-3)
    assert pinhole.fy == pytest.approx(camera.gamma2 / (1 + camera.xi), rel=1e-3)
    assert (pinhole.cx, pinhole.cy) == pytest.approx((camera.u0, camera.v0), abs=1e-3)
    rays, valid = z_depth_rays(torch.tensor([[0.6, 0.0, 0.8], [1.0, 0.0, -0.1]]), torch.tensor([True, True]))
    torch.testing.assert_close(rays[0], torch.tensor([0.75, 0.0, 1.0]))
    assert valid.tolist() == [True, False]  # behind the image plane: no z-depth reaches it


def test_left_and_right_cameras_look_left_and_right(rig):
    for name, side in (("image_02", 1.0), ("image_03", -1.0)):
        camera = rig[name].camera
        axis, _ = camera.unproject(np.array([camera.u0, camera.v0]))
        direction = rig[name].ego_from_camera[:3, :3] @ axis
        assert math.degrees(math.atan2(direction[1], direction[0])) == pytest.approx(90 * side, abs=5)


def test_ga_hf_runs_on_the_real_kitti360_rig(rig):
    torch.manual_seed(0)
    config = build_config("ga_hf_c", "kitti360", "tiny")
    assert config.camera.input_size == INPUT
    tables = [feature_ray_table(rig[n].camera, rig[n].camera.size, CROP, INPUT, 16) for n in ("image_02", "image_03")]
    batch = synthetic_batch(config)
    batch.rays = torch.stack([t[0] for t in tables])[None].expand(2, -1, -1, -1, -1).clone()
    batch.ray_valid = torch.stack([t[1] for t in tables])[None].expand(2, -1, -1, -1).clone()
    transforms = torch.tensor(np.stack([rig[n].ego_from_camera for n in ("image_02", "image_03")]), dtype=torch.float32)
    batch.cam_to_ego = transforms[None].expand(2, -1, -1, -1).clone()
    model = Detector(config)
    grid: PolarGrid = model.view_transform.grid
    _, phi = grid.cell_centres(dtype=torch.float64)
    for camera, side in ((0, 1.0), (1, -1.0)):  # splat one camera at a time: its mass sits on its side
        only = Batch(**{**batch.__dict__, "ray_valid": batch.ray_valid.clone()})
        only.ray_valid[:, 1 - camera] = False
        with torch.no_grad():
            mass = model.camera_bev(only).abs().sum((0, 1)).double()
        mean_direction = math.degrees(math.atan2((mass * phi.sin()).sum(), (mass * phi.cos()).sum()))
        assert mean_direction == pytest.approx(90 * side, abs=15)
    losses = model(batch)
    losses["total"].backward()
    assert model.image_backbone.trunk.conv1.weight.grad.abs().sum() > 0
