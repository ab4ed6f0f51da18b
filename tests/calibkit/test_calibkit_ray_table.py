"""Ray lookup tables: equal to the model's unprojection under crop and resize, cached once per geometry."""
from __future__ import annotations

import numpy as np
import pytest

import calibkit
from calib_cameras import KITTI360_YAMLS
from calibkit import raytable
from calibkit.cli_support import UserError


@pytest.fixture(scope="module")
def camera():
    return calibkit.load_camera(KITTI360_YAMLS[0], tangential=False)


def test_full_table_equals_unprojection_of_every_pixel(camera, tmp_path):
    table = calibkit.ray_table(camera, cache_dir=tmp_path)
    assert table.rays.shape == (1400, 1400, 3) and table.rays.dtype == np.float32 and table.size == (1400, 1400)
    rows = np.array([0, 1, 700, 1399])
    u, v = np.meshgrid(np.arange(1400.0), rows)
    rays, valid = camera.unproject(np.stack([u, v], axis=-1))
    np.testing.assert_array_equal(table.valid[rows], valid)
    np.testing.assert_allclose(table.rays[rows][valid], rays[valid], atol=1e-7)


def test_crop_and_resize_follow_the_pixel_centre_rule(camera, tmp_path):
    """crop by (dx, dy): c' = c - (dx, dy); resize by s: c' = (c + 0.5) s - 0.5."""
    crop, resize = (100, 500, 1200, 400), (600, 200)  # s = 0.5 both ways
    table = calibkit.ray_table(camera, crop=crop, resize=resize, cache_dir=tmp_path)
    assert table.size == (600, 200)
    out = np.array([[0.0, 0.0], [599.0, 199.0], [300.0, 17.0]])
    source = (out + 0.5) / 0.5 - 0.5 + np.array([100.0, 500.0])
    rays, _ = camera.unproject(source)
    np.testing.assert_allclose(table.rays[out[:, 1].astype(int), out[:, 0].astype(int)], rays, atol=1e-7)
    half = calibkit.ray_table(camera, image_size=(700, 700), cache_dir=tmp_path)  # a half-resolution image
    rays, _ = camera.unproject(np.array([[(10 + 0.5) * 2 - 0.5, (20 + 0.5) * 2 - 0.5]]))
    np.testing.assert_allclose(half.rays[20, 10], rays[0], atol=1e-7)


def test_tables_are_cached_in_memory_and_on_disk(camera, tmp_path, monkeypatch):
    first = calibkit.ray_table(camera, crop=(0, 0, 64, 48), cache_dir=tmp_path)
    assert calibkit.ray_table(camera, crop=(0, 0, 64, 48), cache_dir=tmp_path) is first
    files = list(tmp_path.glob("*.npz"))
    assert [path.stem for path in files] == [first.key]
    with pytest.raises(ValueError):
        first.rays[0, 0, 0] = 1.0  # shared tables are read-only
    raytable._MEMORY.clear()
    monkeypatch.setattr(raytable, "compute_ray_table", lambda *args, **kwargs: pytest.fail("recomputed"))
    again = calibkit.ray_table(camera, crop=(0, 0, 64, 48), cache_dir=tmp_path)
    np.testing.assert_array_equal(again.rays, first.rays)


def test_cache_key_depends_on_calibration_and_geometry(camera):
    key = raytable.table_key(camera, None, None, None, np.float32)
    assert key == raytable.table_key(calibkit.load_camera(KITTI360_YAMLS[0], tangential=False), None, None, None,
                                     np.float32)
    others = [raytable.table_key(camera.replace(u0=camera.u0 + 1e-9), None, None, None, np.float32),
              raytable.table_key(camera, None, (0, 0, 10, 10), None, np.float32),
              raytable.table_key(camera, None, None, (700, 700), np.float32),
              raytable.table_key(camera, None, None, None, np.float64)]
    assert len({key, *others}) == 5


def test_crop_outside_the_image_is_rejected(camera):
    with pytest.raises(UserError, match="crop"):
        calibkit.ray_table(camera, crop=(1300, 0, 200, 10), cache_dir=False)
