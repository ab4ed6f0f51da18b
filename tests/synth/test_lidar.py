"""LiDAR ray casting against closed forms, and scan noise/dropout statistics."""
from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from converters.synth.geometry import pose_from_xyz_yaw
from converters.synth.lidar import NO_RETURN, carla_lidar_pattern, hdl64e_pattern, os1_128_pattern, simulate_scan
from converters.synth.raycast import Caster
from converters.synth.scene import SceneMesh, build_scene, placed_template
from converters.synth.world import generate_world


def _slab_distance(origins, directions, centre, size, yaw):
    """Closed-form ray / oriented-box intersection distance (inf when missed)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    o = (origins - centre) @ rotation
    d = directions @ rotation
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-np.asarray(size) / 2 - o) / d
        t2 = (np.asarray(size) / 2 - o) / d
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((far >= near) & (far > 0), np.where(near > 0, near, far), np.inf)


def test_ray_casting_matches_closed_form_box_and_plane_intersections():
    rng = np.random.default_rng(0)
    boxes = [(np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), 1.0]), rng.uniform(0.5, 4, 3), rng.uniform(-3, 3))
             for _ in range(12)]
    parts = [placed_template("crate", size, centre, yaw, (1, 1, 1), i) for i, (centre, size, yaw) in enumerate(boxes)]
    vertices = np.concatenate([p["vertices"] for p in parts])
    scene = SceneMesh(vertices.astype(np.float32), np.concatenate([p["material"] for p in parts]),
                      np.concatenate([p["colour"] for p in parts]).astype(np.float32),
                      np.concatenate([p["owner"] for p in parts]), np.concatenate([p["uv"] for p in parts]),
                      np.zeros(3))
    origins = np.array([0.0, 0.0, 1.7])
    directions = rng.normal(size=(20000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    hits = Caster(scene).cast(origins, directions)
    reference = np.stack([_slab_distance(origins[None], directions, *box) for box in boxes], 1)
    nearest = reference.min(1)
    np.testing.assert_array_equal(np.isfinite(hits.distance), np.isfinite(nearest))
    finite = np.isfinite(nearest)
    assert finite.sum() > 1000
    np.testing.assert_allclose(hits.distance[finite], nearest[finite], atol=2e-4)
    owner = scene.owner[hits.triangle[finite]]
    np.testing.assert_array_equal(owner, reference[finite].argmin(1))


@pytest.fixture(scope="module")
def street_scan():
    world = generate_world(3, 2, 0.1)
    scene = build_scene(world, 0, include_ego_body=False)
    caster = Caster(scene)
    pose = pose_from_xyz_yaw(np.array([0.77, 0.0, 1.73]), 0.0)
    pose = world.ego_pose(0.0) @ pose
    pose[:3, 3] -= scene.origin
    pattern = hdl64e_pattern()
    scan = simulate_scan(caster, pose, pattern, np.random.default_rng(1))
    return world, scene, caster, pose, pattern, scan


def test_every_return_lies_on_a_world_surface_within_the_noise(street_scan):
    world, scene, caster, pose, pattern, scan = street_scan
    valid = scan.valid
    assert valid.mean() > 0.6
    true_scene = scan.true_points[valid] @ pose[:3, :3].T + pose[:3, 3]
    mesh = o3d.t.geometry.RaycastingScene()
    mesh.add_triangles(o3d.core.Tensor(scene.vertices.reshape(-1, 3)),
                       o3d.core.Tensor(np.arange(3 * len(scene.vertices), dtype=np.uint32).reshape(-1, 3)))
    distance = mesh.compute_distance(o3d.core.Tensor(true_scene.astype(np.float32))).numpy()
    assert np.percentile(distance, 99.9) < 2e-3 and distance.max() < 1e-2
    error = np.linalg.norm(scan.points[valid] - scan.true_points[valid], axis=1)
    assert error.max() < 6 * pattern.range_noise_std
    assert np.std(scan.range[valid] - np.linalg.norm(scan.true_points[valid], axis=1)) == pytest.approx(
        pattern.range_noise_std, rel=0.05)
    # Points owned by an object lie inside that object's annotated box.
    centres, yaws, _ = world.actor_states(0.0)
    owners = scan.owner[valid]
    for actor in np.unique(owners[owners >= 0]):
        points = true_scene[owners == actor] + scene.origin - centres[actor]
        c, s = np.cos(yaws[actor]), np.sin(yaws[actor])
        local = np.stack([c * points[:, 0] + s * points[:, 1], -s * points[:, 0] + c * points[:, 1], points[:, 2]], 1)
        assert np.all(np.abs(local) <= world.actors[actor].size / 2 + 2e-3), world.actors[actor].kind.name


def test_dropouts_and_intensity(street_scan):
    _, scene, caster, pose, pattern, scan = street_scan
    assert np.all(scan.owner[~scan.valid] == NO_RETURN)
    assert np.all(scan.points[~scan.valid] == 0)
    intensity = scan.reflectivity[scan.valid]
    assert 0 <= intensity.min() and intensity.max() <= 1 and intensity.std() > 0.05
    # Retro-reflective lane paint is brighter than asphalt.
    road_z = np.abs(scan.true_points[..., 2] + 1.73) < 0.01
    bright = scan.reflectivity[scan.valid & road_z]
    assert np.percentile(bright, 99) > 0.3 > 0.1 > np.median(bright)


@pytest.mark.parametrize("factory", [hdl64e_pattern, os1_128_pattern, carla_lidar_pattern])
def test_flat_ground_rings_follow_the_beam_elevations(factory):
    pattern = factory(0.25)
    half = 1000.0
    quad = np.array([[[-half, -half, 0], [half, -half, 0], [half, half, 0]], [[-half, -half, 0], [half, half, 0],
                                                                                [-half, half, 0]]], np.float32)
    scene = SceneMesh(quad, np.zeros(2, np.int16), np.ones((2, 3), np.float32), np.full(2, -1, np.int32),
                      np.zeros((2, 3, 2), np.float32), np.zeros(3))
    height = 1.8
    clean = type(pattern)(**{**pattern.__dict__, "range_noise_std": 0.0, "dropout": 0.0})
    scan = simulate_scan(Caster(scene), pose_from_xyz_yaw(np.array([0, 0, height]), 0.0), clean,
                         np.random.default_rng(0))
    elevation = np.radians(pattern.elevation_deg)
    expected = height / np.sin(-elevation)
    for beam in range(pattern.beams):
        if elevation[beam] < 0 and expected[beam] * np.cos(elevation[beam]) < pattern.max_range * 0.9:
            row = scan.range[beam][scan.valid[beam]] - pattern.beam_origin_offset
            assert row.size >= 0.6 * pattern.columns   # grazing returns drop out more often
            np.testing.assert_allclose(row, expected[beam], rtol=2e-4, atol=1e-3)
        elif elevation[beam] >= 0:
            assert not scan.valid[beam].any()


def test_rolling_scan_records_each_column_from_its_own_firing_pose():
    pattern = hdl64e_pattern(0.25)
    clean = type(pattern)(**{**pattern.__dict__, "range_noise_std": 0.0, "dropout": 0.0})
    wall_x, half = 30.0, 500.0     # a wall facing the sensor, the sensor driving towards it at 20 m/s
    quad = np.array([[[wall_x, -half, -half], [wall_x, half, -half], [wall_x, half, half]],
                     [[wall_x, -half, -half], [wall_x, half, half], [wall_x, -half, half]]], np.float32)
    scene = SceneMesh(quad, np.zeros(2, np.int16), np.ones((2, 3), np.float32), np.full(2, -1, np.int32),
                      np.zeros((2, 3, 2), np.float32), np.zeros(3))
    speed = 20.0
    time = np.arange(clean.columns) * clean.scan_period / clean.columns
    poses = pose_from_xyz_yaw(np.stack([speed * time, 0 * time, 0 * time + 1.8], 1), 0 * time)
    caster = Caster(scene)
    rolling = simulate_scan(caster, poses, clean, np.random.default_rng(0))
    snapshot = simulate_scan(caster, poses[0], clean, np.random.default_rng(0))
    for scan, travelled in ((rolling, speed * time), (snapshot, 0 * time)):
        assert np.array_equal(scan.time, time)
        beams, columns = np.nonzero(scan.valid & (np.abs(scan.points[..., 1]) < 20))
        assert len(columns) > 500
        np.testing.assert_allclose(scan.points[beams, columns, 0], wall_x - travelled[columns], atol=2e-3)
