"""World generator: determinism, realistic content, smooth motion, objects all around the ego."""
from __future__ import annotations

import numpy as np
import pytest

from converters.synth.catalogue import KINDS
from converters.synth.meshes import template
from converters.synth.world import EGO_REAR_OVERHANG, EGO_SIZE, generate_world


@pytest.fixture(scope="module")
def world():
    return generate_world(5, 120, 0.1)


def test_same_seed_same_world_and_different_seed_different_world(world):
    again = generate_world(5, 120, 0.1)
    np.testing.assert_array_equal(world.road.xy, again.road.xy)
    np.testing.assert_array_equal(world.actor_states(3.0)[0], again.actor_states(3.0)[0])
    other = generate_world(6, 120, 0.1)
    assert not np.allclose(world.road.xy[:50], other.road.xy[:50])


def test_every_kind_occurs_with_realistic_sizes():
    kinds = {}
    for seed in range(4):
        for actor in generate_world(seed, 200, 0.1).actors:
            kinds.setdefault(actor.kind.name, []).append(actor.size)
    assert set(kinds) == set(KINDS)
    for name, sizes in kinds.items():
        sizes = np.array(sizes)
        kind = KINDS[name]
        if name == "smallpole":   # also the support poles of signs and traffic lights, sized to them
            continue
        assert np.all(np.abs(sizes - kind.size_mean) <= 2 * np.array(kind.size_std) + 1e-9), name
    cars = np.array(kinds["parked_car"])
    assert 4.0 < cars[:, 0].mean() < 4.9 and 1.6 < cars[:, 1].mean() < 2.0


def test_motion_is_smooth_and_velocity_is_the_derivative(world):
    times = np.arange(0.0, 11.9, 0.1)
    states = [world.actor_states(t) for t in times]
    centres = np.array([s[0] for s in states])
    velocities = np.array([s[2] for s in states])
    moving = np.array([a.moving for a in world.actors])
    assert moving.sum() >= 5 and (~moving).sum() >= 20
    finite_difference = (centres[2:] - centres[:-2]) / 0.2
    np.testing.assert_allclose(finite_difference, velocities[1:-1], atol=0.05)
    acceleration = np.diff(velocities, axis=0) / 0.1
    assert np.abs(acceleration[:, moving]).max() < 4.0
    assert np.all(velocities[:, ~moving] == 0)
    speeds = np.linalg.norm(velocities[:, moving, :2], axis=-1)
    assert speeds.max() < 20.0


def test_ego_speed_and_heading_change(world):
    poses = world.ego_pose(np.arange(0.0, 11.9, 0.1))
    speed = np.linalg.norm(np.diff(poses[:, :2, 3], axis=0), axis=1) / 0.1
    assert 2.0 < speed.min() and speed.max() < 16.0 and speed.max() - speed.min() > 0.5
    heading = np.unwrap(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
    assert np.abs(np.diff(heading)).max() / 0.1 < 0.3           # yaw rate of a normal drive (rad/s)
    assert np.ptp(heading) > np.radians(1.0)


def test_objects_all_around_the_ego_and_never_inside_it(world):
    populated = {"front": 0, "left": 0, "back": 0, "right": 0}
    for t in world.times:
        centres, yaws, _ = world.actor_states(t)
        ego = world.ego_pose(t)
        local = (centres - ego[:3, 3]) @ ego[:3, :3]
        near = np.linalg.norm(local[:, :2], axis=1) < 40
        angle = np.degrees(np.arctan2(local[near, 1], local[near, 0]))
        sectors = {"front": np.abs(angle) < 45, "left": (angle > 45) & (angle < 135),
                   "back": np.abs(angle) > 135, "right": (angle < -45) & (angle > -135)}
        for name, mask in sectors.items():
            populated[name] += bool(mask.any())
        relative = yaws - np.arctan2(ego[1, 0], ego[0, 0])
        c, s = np.abs(np.cos(relative)), np.abs(np.sin(relative))
        half_l, half_w = world.sizes[:, 0] / 2, world.sizes[:, 1] / 2
        extent = np.stack([c * half_l + s * half_w, s * half_l + c * half_w], 1)   # object AABB in the ego frame
        body_centre = np.array([EGO_SIZE[0] / 2 - EGO_REAR_OVERHANG, 0.0])
        gap = np.abs(local[:, :2] - body_centre) - (np.array(EGO_SIZE[:2]) / 2 + extent)
        assert np.all(np.any(gap > 0, axis=1)), "an object overlaps the ego"
    assert min(populated.values()) >= 0.9 * len(world.times), populated


def test_templates_stay_inside_their_box():
    for kind in KINDS.values():
        vertices = template(kind.template).vertices
        points = vertices.reshape(-1, 3)
        np.testing.assert_allclose(points.min(0), -0.5, err_msg=kind.name)   # the box is the tight bound
        np.testing.assert_allclose(points.max(0), 0.5, err_msg=kind.name)
