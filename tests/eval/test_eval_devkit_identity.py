"""Every reported number equals nuscenes-devkit 1.2.0's (|Δ| ≤ 1e-6, NaN in the same places) on random scenes.

All cases go to the devkit in one oracle subprocess; the devkit builds its boxes with its own loaders and filters.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from devkit_oracle import run_oracle
from eval_scenes import oracle_case, random_scene, recall_grid_scene
from pyquaternion import Quaternion

import eval
from eval.config import EvalConfig
from eval.presets import NUSCENES_ATTRIBUTES
from eval.synthetic import synthetic_corpus

ORACLE_SCRIPT = Path(__file__).parent / "oracle" / "devkit_detection_eval.py"
TOLERANCE = 1e-6


def literal_devkit_vocabulary() -> EvalConfig:
    """A non-nuScenes vocabulary holding some devkit-triggering names, other thresholds, weights and metrics."""
    return EvalConfig(
        name="custom", class_range={"alpha": 35, "barrier": 25, "traffic_cone": 20, "bicycle": 30},
        dist_ths=(0.25, 1.0, 3.0), dist_th_tp=1.0, min_recall=0.2, min_precision=0.05, max_boxes_per_sample=80,
        mean_ap_weight=2, tp_metrics=("trans_err", "orient_err", "vel_err", "attr_err"),
        attribute_names=NUSCENES_ATTRIBUTES[:4],
        nan_metrics={"traffic_cone": ("attr_err", "vel_err", "orient_err"), "barrier": ("attr_err", "vel_err")},
        yaw_periods={"barrier": math.pi}, bike_rack_classes=("bicycle",))


def sector_subsets(gt: dict, submission: dict, sectors: eval.Sectors) -> dict[str, tuple[dict, dict]]:
    """Split a scene by sector, computed here independently with pyquaternion and math.atan2."""
    def sector_of(box: dict) -> str:
        pose = gt["ego_poses"][box["sample_token"]]
        offset = np.array(box["translation"]) - np.array(pose["translation"])
        x, y, _ = Quaternion(pose["rotation"]).inverse.rotate(offset)
        azimuth = math.degrees(math.atan2(y, x))
        while azimuth < sectors.bounds_deg[0]:
            azimuth += 360.0
        for name, low, high in zip(sectors.names, sectors.bounds_deg, sectors.bounds_deg[1:]):
            if low <= azimuth < high:
                return name
        raise AssertionError(azimuth)

    out = {}
    for name in sectors.names:
        sub_gt = dict(gt, results={t: [b for b in bs if sector_of(b) == name] for t, bs in gt["results"].items()})
        sub_pred = dict(submission, results={t: [b for b in bs if sector_of(b) == name]
                                             for t, bs in submission["results"].items()})
        out[name] = (sub_gt, sub_pred)
    return out


def band_subsets(gt: dict, submission: dict, bounds: tuple[float, ...]) -> list[tuple[dict, dict]]:
    def band_of(box: dict) -> int:
        pose = gt["ego_poses"][box["sample_token"]]["translation"]
        dx, dy = box["translation"][0] - pose[0], box["translation"][1] - pose[1]
        r = math.sqrt(dx * dx + dy * dy)
        return next(k for k in range(len(bounds) - 1) if bounds[k] <= r < bounds[k + 1])

    return [(dict(gt, results={t: [b for b in bs if band_of(b) == k] for t, bs in gt["results"].items()}),
             dict(submission, results={t: [b for b in bs if band_of(b) == k]
                                       for t, bs in submission["results"].items()}))
            for k in range(len(bounds) - 1)]


def build_cases():
    """(label, our result, oracle case, config) for every comparison."""
    cases = []
    nuscenes, kitti = eval.preset("nuscenes"), eval.preset("kitti360")
    plans = ([(nuscenes, True, seed) for seed in range(30)]
             + [(eval.preset("fisheye3dod"), True, 100 + s) for s in range(10)]
             + [(eval.preset("dur360bev"), True, 200 + s) for s in range(8)]
             + [(kitti, False, 300 + s) for s in range(12)]
             + [(literal_devkit_vocabulary(), True, 400 + s) for s in range(10)])
    for index, (config, devkit_rules, seed) in enumerate(plans):
        gt, submission = random_scene(config, seed, n_samples=6 + seed % 7)
        result = eval.evaluate(gt, submission, config=config, sectors=4 if seed % 5 == 0 else None)
        cases.append((f"{config.name}-seed{seed}", result, oracle_case(config, gt, submission, devkit_rules,
                                                                          details=index % 4 == 0), config))
        if seed % 5 == 0:
            for name, (sub_gt, sub_pred) in sector_subsets(gt, submission, eval.Sectors()).items():
                cases.append((f"{config.name}-seed{seed}-sector-{name}", result.sectors[name],
                              oracle_case(config, sub_gt, sub_pred, devkit_rules), config))
    bounds = (0.0, 20.0, 40.0, math.inf)
    gt, submission = random_scene(nuscenes, 77, n_samples=10)
    result = eval.evaluate(gt, submission, config=nuscenes, range_bands=list(bounds))
    for (sub_gt, sub_pred), name in zip(band_subsets(gt, submission, bounds), result.range_bands):
        cases.append((f"nuscenes-band-{name}", result.range_bands[name],
                      oracle_case(nuscenes, sub_gt, sub_pred, True), nuscenes))
    for hits in (35, 41, 57, 70, 95, 100):
        gt, submission = recall_grid_scene(nuscenes, "car", 100, hits)
        cases.append((f"recall-grid-{hits}", eval.evaluate(gt, submission, config=nuscenes),
                      oracle_case(nuscenes, gt, submission, True, details=True), nuscenes))
    gt, submission = random_scene(nuscenes, 999, n_samples=5)
    submission = dict(submission, results={t: [] for t in submission["results"]})
    cases.append(("empty-submission", eval.evaluate(gt, submission, config=nuscenes),
                  oracle_case(nuscenes, gt, submission, True), nuscenes))
    gt, submission = synthetic_corpus(nuscenes, 40, gt_per_sample=25, seed=7)
    cases.append(("synthetic-corpus", eval.evaluate(gt, submission, config=nuscenes),
                  oracle_case(nuscenes, gt, submission, True, details=True), nuscenes))
    for hits in (100, 35):  # negative scores: accepted by the devkit only when recall reaches 1.0
        gt, submission = recall_grid_scene(nuscenes, "pedestrian", 100, hits)
        for boxes in submission["results"].values():
            for box in boxes:
                box["detection_score"] -= 2.0
        try:
            ours = eval.evaluate(gt, submission, config=nuscenes, allow_negative_scores=True)
        except eval.EvalInputError:
            ours = None
        cases.append((f"negative-scores-{hits}", ours, oracle_case(nuscenes, gt, submission, True), nuscenes))
    return cases


@pytest.fixture(scope="module")
def compared():
    cases = build_cases()
    answers = run_oracle(ORACLE_SCRIPT, {"cases": [case for _, _, case, _ in cases]})["results"]
    return [(label, ours, answer, case, config) for (label, ours, case, config), answer in zip(cases, answers)]


def assert_close(label: str, what: str, ours: float, theirs: float | None) -> None:
    theirs = math.nan if theirs is None else theirs
    assert math.isnan(ours) == math.isnan(theirs), f"{label}: {what}: ours {ours}, devkit {theirs} (NaN mismatch)"
    if not math.isnan(ours):
        assert abs(ours - theirs) <= TOLERANCE, f"{label}: {what}: ours {ours!r}, devkit {theirs!r}"


def test_devkit_aborts_exactly_where_we_refuse(compared):
    outcomes = {label: (ours is None, "error" in answer) for label, ours, answer, _, _ in compared}
    assert outcomes["negative-scores-35"] == (True, True)
    assert outcomes["negative-scores-100"] == (False, False)
    assert all(refused == aborted for refused, aborted in outcomes.values()), outcomes


def test_every_metric_matches_the_devkit(compared):
    assert len(compared) > 100
    worst = 0.0
    for label, ours, answer, case, config in compared:
        if ours is None:
            continue
        assert "error" not in answer, f"{label}: the devkit failed: {answer.get('traceback', answer['error'])}"
        back = case["rename_back"]
        theirs = {key: {back.get(c, c): v for c, v in answer[key].items()}
                  for key in ("label_aps", "label_tp_errors", "mean_dist_aps")}
        for c in config.class_names:
            for d in config.dist_ths:
                assert_close(label, f"AP {c}@{d}", ours.label_aps[c][d], theirs["label_aps"][c][str(float(d))])
                worst = max(worst, abs(ours.label_aps[c][d] - theirs["label_aps"][c][str(float(d))]))
            for m in config.tp_metrics:
                assert_close(label, f"{m} {c}", ours.label_tp_errors[c][m], theirs["label_tp_errors"][c][m])
            assert_close(label, f"mean_dist_ap {c}", ours.mean_dist_aps[c], theirs["mean_dist_aps"][c])
        assert_close(label, "mean_ap", ours.mean_ap, answer["mean_ap"])
        assert_close(label, "nd_score", ours.nd_score, answer["nd_score"])
        for m in config.tp_metrics:
            assert_close(label, f"tp_errors {m}", ours.tp_errors[m], answer["tp_errors"][m])
            assert_close(label, f"tp_scores {m}", ours.tp_scores[m], answer["tp_scores"][m])
        if set(config.tp_metrics) == set(eval.config.TP_METRIC_NAMES):
            for name, metrics in config.nds_variants.items():
                k = len(metrics)
                expected = (k * answer["mean_ap"] + sum(answer["tp_scores"][m] for m in metrics)) / (2 * k)
                assert_close(label, name, ours.nds_variants[name], expected)
    assert worst <= TOLERANCE


def test_curves_match_the_devkit(compared):
    checked = 0
    for label, ours, answer, case, config in compared:
        if ours is None or "details" not in answer:
            continue
        back = case["rename_back"]
        mine = ours.curves()
        for key, theirs in answer["details"].items():
            name, threshold = key.split(":")
            entry = mine[f"{back.get(name, name)}:{float(threshold)}"]
            for field, values in theirs.items():
                np.testing.assert_allclose(entry[field], values, atol=TOLERANCE, rtol=0,
                                           err_msg=f"{label}: {key} {field}")
            checked += 1
    assert checked > 100


def test_scenes_exercise_the_edge_cases(compared):
    """The corpus really contains what the identity claim covers."""
    seen = {"score_ties": False, "nan_cells": False, "no_gt_class": False, "tp_error_one": False,
            "perfect_ap": False, "zero_ap_with_gt": False}
    for _label, ours, _answer, _case, config in compared:
        if ours is None:
            continue
        counts = ours.counts()
        aps = ours.label_aps
        for c in config.class_names:
            if counts["gt"][c] == 0 and counts["pred"][c] > 0:
                seen["no_gt_class"] = True
            if counts["gt"][c] > 0 and all(v == 0 for v in aps[c].values()):
                seen["zero_ap_with_gt"] = True
            if any(v > 1.0 for v in aps[c].values()):
                seen["perfect_ap"] = True
            errors = ours.label_tp_errors[c]
            seen["nan_cells"] |= any(math.isnan(v) for v in errors.values())
            seen["tp_error_one"] |= counts["gt"][c] > 0 and any(v == 1.0 for v in errors.values())
        scores = ours.passes.curves.confidence
        seen["score_ties"] |= bool(np.any((np.diff(scores, axis=-1) == 0) & (scores[..., 1:] > 0)))
    assert all(seen.values()), seen
