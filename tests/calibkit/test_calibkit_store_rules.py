"""``calibkit.store_rules``: the devkit's box-velocity rule in closed form, and the version-folder lookup."""
import math

import pytest

from calibkit.store_rules import MAX_VELOCITY_GAP_S, box_velocity, table_folder


def chain(times, xs):
    """Annotations of one instance at samples with these times (s) and x positions (m)."""
    annotations = {f"a{k}": {"token": f"a{k}", "sample_token": f"s{k}", "translation": [x, 2.0 * x, 0.5],
                             "prev": f"a{k - 1}" if k else "", "next": f"a{k + 1}" if k + 1 < len(xs) else ""}
                   for k, x in enumerate(xs)}
    return annotations, {f"s{k}": t for k, t in enumerate(times)}


def test_centred_one_sided_and_lone_velocities():
    annotations, seconds = chain([0.0, 0.5, 1.5], [0.0, 1.0, 4.0])
    assert box_velocity(annotations["a1"], annotations, seconds) == pytest.approx((4.0 / 1.5, 8.0 / 1.5, 0.0))
    assert box_velocity(annotations["a0"], annotations, seconds) == pytest.approx((2.0, 4.0, 0.0))
    lone = {"token": "b", "sample_token": "s0", "translation": [0, 0, 0], "prev": "", "next": ""}
    assert all(math.isnan(v) for v in box_velocity(lone, {"b": lone}, seconds))


@pytest.mark.parametrize("times,nan", [([0.0, 1.4, 2.9], False),   # centred gap 2.9 s <= 2 x 1.5 s
                                       ([0.0, 1.6, 3.1], True),    # centred gap 3.1 s > 3 s
                                       ([0.0, 0.0, 0.0], True)])   # no time between the neighbours
def test_the_gap_limit_doubles_with_both_neighbours(times, nan):
    annotations, seconds = chain(times, [0.0, 1.0, 2.0])
    assert MAX_VELOCITY_GAP_S == 1.5
    assert math.isnan(box_velocity(annotations["a1"], annotations, seconds)[0]) is nan


def test_table_folder(tmp_path):
    (tmp_path / "v1.0-a").mkdir()
    (tmp_path / "v1.0-a" / "sample.json").write_text("[]")
    assert table_folder(tmp_path) == tmp_path / "v1.0-a" == table_folder(tmp_path / "v1.0-a")
    (tmp_path / "v1.0-b").mkdir()
    (tmp_path / "v1.0-b" / "sample.json").write_text("[]")
    assert table_folder(tmp_path, "v1.0-b") == tmp_path / "v1.0-b"
    with pytest.raises(ValueError, match="found v1.0-a, v1.0-b"):
        table_folder(tmp_path)
    with pytest.raises(ValueError, match="sample.json missing"):
        table_folder(tmp_path, "v1.0-c")
