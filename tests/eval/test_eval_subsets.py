"""Sector and range-band assignment on boxes at known azimuths and distances."""
from __future__ import annotations

import math

import numpy as np
import pytest
from eval_scenes import random_scene

import eval
from eval.geometry import to_ego_frame


@pytest.mark.parametrize("xy,expected", [
    ((1.0, 0.0), "Front"), ((0.0, 0.0), "Front"), ((1.0, 1.0), "Left"), ((1.0, 0.999999), "Front"),
    ((0.0, 1.0), "Left"), ((-1.0, 1.0), "Back"), ((-1.0, 0.0), "Back"), ((-1.0, -0.0), "Back"),
    ((-1.0, -1.0), "Right"), ((0.0, -1.0), "Right"), ((1.0, -1.0), "Front"), ((1.0, -1.000001), "Right"),
])
def test_default_sectors(xy, expected):
    sectors = eval.Sectors()
    assert sectors.names[int(sectors.assign(np.array([xy]))[0])] == expected


def test_uniform_sectors_and_bounds():
    eight = eval.Sectors.uniform(8)
    assert eight.bounds_deg[0] == -22.5 and eight.names[2] == "Left"
    angles = np.radians([0, 30, 90, 179, -100])
    assert eight.assign(np.column_stack([np.cos(angles), np.sin(angles)])).tolist() == [0, 1, 2, 4, 6]
    custom = eval.Sectors(bounds_deg=(0.0, 120.0, 240.0, 360.0), names=("a", "b", "c"))
    assert custom.assign(np.array([[1.0, -1e-20], [-1.0, 0.0]])).tolist() == [0, 1]
    with pytest.raises(eval.EvalInputError):
        eval.Sectors(bounds_deg=(0.0, 90.0, 180.0), names=("a", "b"))


def test_ego_frame_rotation():
    # Ego at (10, 5) facing +y (yaw 90°): a box at global (10, 8) is straight ahead, one at (13, 5) to the right.
    pose_t = np.array([[10.0, 5.0, 0.0]] * 2)
    pose_q = np.array([[math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]] * 2)
    ego = to_ego_frame(np.array([[10.0, 8.0, 1.0], [13.0, 5.0, 1.0]]), pose_t, pose_q)
    np.testing.assert_allclose(ego, [[3.0, 0.0, 1.0], [0.0, -3.0, 1.0]], atol=1e-12)
    assert eval.Sectors().assign(ego[:, :2]).tolist() == [0, 3]


def test_range_bands():
    bands = eval.RangeBands((0.0, 20.0, 40.0, math.inf))
    assert bands.assign(np.array([0.0, 19.999, 20.0, 39.99, 40.0, 1e9])).tolist() == [0, 0, 1, 1, 2, 2]
    assert bands.names == ("[0, 20) m", "[20, 40) m", "[40, inf) m")
    assert eval.RangeBands((5.0, 10.0)).assign(np.array([4.0, 10.0])).tolist() == [-1, -1]


def test_subsets_partition_the_boxes():
    config = eval.preset("nuscenes")
    gt, submission = random_scene(config, seed=21, n_samples=10)
    result = eval.evaluate(gt, submission, config=config, sectors=4, range_bands=[0, 15, 30, math.inf])
    total_gt, total_pred = result.passes.gt_counts, result.passes.pred_counts
    for subsets in (result.sectors, result.range_bands):
        assert sum(s.passes.gt_counts for s in subsets.values()).tolist() == total_gt.tolist()
        assert sum(s.passes.pred_counts for s in subsets.values()).tolist() == total_pred.tolist()
    with_gt = eval.evaluate(gt, submission, config=config, sectors=4, class_rule="with_gt")
    for name, sub in with_gt.sectors.items():
        assert set(sub.mean_dist_aps) == {c for c, n in sub.counts()["gt"].items() if n > 0}
        assert sub.mean_ap == pytest.approx(np.mean(list(sub.mean_dist_aps.values())))
