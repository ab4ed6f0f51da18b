"""Robust OCam fitting on synthetic corners (exact projection of known lenses plus noise): planted outlier views
and corners are removed by the stated rules and the fit equals the fit without them; the order choice on held-out
views widens at the range edge; a rig is only averaged from shared views that agree."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.fit.dual import agreeing_views
from calibkit.fit.ocam import fit_ocam
from calibkit.fit.order import choose_order
from calibkit.fit.pipeline import _ocam_residuals, reject_outliers
from test_calibkit_fit_ocam import board, observe

SIZE = (1024, 768)


@pytest.fixture(scope="module")
def corners():
    """(lens, board points, noisy corners (7, 35, 2), file names) of a 220° lens, 0.02 px noise per axis."""
    lens = calibkit.OCam.equidistant(*SIZE, 220.0, radius=380, cx=515.7, cy=390.2)
    rng = np.random.default_rng(3)
    points = board()
    clean = observe(lens, points, 7, rng)
    files = [Path(f"view_{k}.png") for k in range(len(clean))]
    return lens, points, clean + rng.normal(0, 0.02, clean.shape), files


def _first_fit(points, pixels, weights):
    fit = fit_ocam(points, pixels, *SIZE, order=4, weights=weights)
    return fit, fit.camera, _ocam_residuals(fit, points, pixels)


def test_a_planted_outlier_view_is_removed_and_the_fit_equals_the_fit_without_it(corners):
    _, points, pixels, files = corners
    planted = pixels.copy()
    planted[5] += np.random.default_rng(9).normal(0, 0.5, planted[5].shape)  # a blurred view: 0.5 px noise
    weights = np.ones(planted.shape[:2])
    fit, camera, _, in_fit, kept, dropped = reject_outliers("ocam", points, planted, SIZE, 4, weights, files,
                                                            _first_fit(points, planted, weights))
    assert not in_fit[5] and in_fit.sum() == 6 and kept[in_fit].all()
    assert [f.name for f, _ in dropped] == ["view_5.png"] and dropped[0][1].startswith("view:")
    without = fit_ocam(points, np.delete(pixels, 5, 0), *SIZE, order=4)
    np.testing.assert_allclose(camera.ss, without.camera.ss, rtol=1e-6)
    np.testing.assert_allclose([camera.xc, camera.yc], [without.camera.xc, without.camera.yc], atol=1e-6)
    # Kept, the same view pulls the fit: the rule is what makes the difference.
    kept_fit = fit_ocam(points, planted, *SIZE, order=4)
    assert abs(kept_fit.camera.xc - without.camera.xc) > 100 * abs(camera.xc - without.camera.xc)


def test_a_corner_off_by_8_px_is_removed_and_its_view_kept(corners):
    lens, points, pixels, files = corners
    planted = pixels.copy()
    planted[2, 17] += [8.0, 0.0]  # one corner inside a neighbouring square, as on a real photo
    weights = np.ones(planted.shape[:2])
    first = _first_fit(points, planted, weights)
    assert np.linalg.norm(first[2][2, 17]) > 1.0  # the robust loss alone leaves it in, visibly off
    fit, camera, residuals, in_fit, kept, dropped = reject_outliers("ocam", points, planted, SIZE, 4, weights,
                                                                    files, first)
    assert in_fit.all() and np.flatnonzero(~kept.ravel()).tolist() == [2 * 35 + 17]
    assert len(dropped) == 1 and dropped[0][0].name == "view_2.png" and dropped[0][1].startswith("corner 17: ")
    assert float(dropped[0][1].split()[2]) == pytest.approx(8.0, abs=0.2)
    assert fit.rms_px == pytest.approx(0.02 * np.sqrt(2), rel=0.15)  # the noise floor over the kept corners
    clean_fit = fit_ocam(points, pixels, *SIZE, order=4)
    np.testing.assert_allclose(camera.ss, clean_fit.camera.ss, rtol=2e-3)


def test_clean_corners_lose_nothing(corners):
    _, points, pixels, files = corners
    weights = np.ones(pixels.shape[:2])
    *_, in_fit, kept, dropped = reject_outliers("ocam", points, pixels, SIZE, 4, weights, files,
                                                _first_fit(points, pixels, weights))
    assert in_fit.all() and kept.all() and dropped == []


def test_order_choice_on_held_out_views_widens_and_warns_at_the_range_edge():
    """A lens of taylor order 6 is at the top of the first range (3-6): the choice widens to 8, says so and
    keeps 6 (order 5 leaves a clearly larger held-out RMS; 7 and 8 gain less than the 5 % margin)."""
    truth = calibkit.OCam.equidistant(*SIZE, 220.0, radius=380, order=6)
    truth = truth.replace(ss=(*truth.ss[:5], truth.ss[5] * 0.9, truth.ss[6]))
    rng = np.random.default_rng(5)
    points = board(8, 6)
    clean = observe(truth, points, 9, rng)
    choice = choose_order(points, clean + rng.normal(0, 0.02, clean.shape), SIZE)
    assert choice.order == 6
    assert set(choice.held_out_rms_px) == {3, 4, 5, 6, 7, 8}
    assert choice.notes == ["order 6 was at the top of the orders tried (3-6); widened to 8"]
    assert choice.held_out_rms_px[5] > 1.05 * choice.held_out_rms_px[6]


def test_rig_views_agree_only_near_their_medoid():
    rng = np.random.default_rng(0)
    truth = Rotation.from_rotvec([0.02, np.pi, -0.01])
    transforms = np.tile(np.eye(4), (7, 1, 1))
    for k in range(7):
        noise = Rotation.from_rotvec(rng.normal(0, np.radians(0.2), 3))
        transforms[k, :3, :3] = (noise * truth).as_matrix()
        transforms[k, :3, 3] = [0.0, 0.0, -0.02] + rng.normal(0, 0.002, 3)
    transforms[5, :3, :3] = (Rotation.from_rotvec([0, 0, np.radians(17)]) * truth).as_matrix()
    transforms[6, :3, 3] += [0.1, 0, 0]
    agree, angle, offset = agreeing_views(transforms)
    assert agree.tolist() == [True] * 5 + [False, False]
    assert angle[5] == pytest.approx(17, abs=1.5) and offset[6] == pytest.approx(0.1, abs=0.01)


def test_no_rig_from_shared_views_that_disagree():
    """Boards beside a back-to-back 220° rig seen by both lenses, but with each rear view taken under another
    lens-to-lens rotation (as two separate recordings): rig.json keeps the nominal layout and says why."""
    from types import SimpleNamespace

    from calibkit.fit.pipeline import estimate_rig

    lens = calibkit.OCam.equidistant(400, 400, 220.0)
    pattern = (7, 4)
    points = board(*pattern) - board(*pattern).mean(0)
    rng = np.random.default_rng(2)
    files, front, rear = [], [], []
    for k in range(4):
        rotation = Rotation.from_rotvec([0, np.pi / 2, 0]) * Rotation.from_rotvec(rng.normal(0, 0.1, 3))
        in_front = rotation.apply(points) + [0.3, 0.0, 0.0]
        wrong = Rotation.from_rotvec([0, 0, np.radians(30 * k)]).as_matrix()  # a different rig per view
        in_rear = in_front @ (np.diag([-1.0, 1.0, -1.0]) @ wrong).T
        files.append(Path(f"v{k}.png"))
        front.append(lens.project(in_front)[0])
        rear.append(lens.project(in_rear)[0])
    results = {name: SimpleNamespace(camera=lens, files=files, pixels=np.array(pixels))
               for name, pixels in (("front", front), ("rear", rear))}
    rig = estimate_rig(results, points, pattern)
    assert rig["views_seen_by_both"] == 4 and rig["views_agreeing"] == 1
    assert rig["front_from_rear"] == np.diag([-1.0, 1.0, -1.0, 1.0]).tolist()
    assert "disagree on the lens-to-lens pose" in rig["reason"] and rig["source"].startswith("nominal")
