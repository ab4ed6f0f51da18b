"""One evaluation pass over filtered boxes: ranking, matching, per-match errors, curves, AP and TP errors."""
from __future__ import annotations

import dataclasses

import numpy as np

from eval.boxes import NO_ATTRIBUTE, BoxSet
from eval.config import TP_METRIC_NAMES, EvalConfig
from eval.curves import CurveSet, average_precision, fill_curves, tp_error
from eval.geometry import norm2, quaternion_yaw, yaw_difference
from eval.matching import class_rank_order, greedy_match


@dataclasses.dataclass
class PassResult:
    """Per-class outcome of one pass.  label_aps (C, T); label_tp_errors (C, 5) in ``TP_METRIC_NAMES`` order with the
    configured NaN cells; gt_counts and pred_counts (C,) after filtering."""

    curves: CurveSet
    label_aps: np.ndarray
    label_tp_errors: np.ndarray
    gt_counts: np.ndarray
    pred_counts: np.ndarray


def match_errors(gt: BoxSet, pred: BoxSet, gt_index: np.ndarray, pred_index: np.ndarray,
                 periods: np.ndarray) -> np.ndarray:
    """(5, M) errors of matched pairs in ``TP_METRIC_NAMES`` order: centre distance, 1 − aligned IoU, |yaw
    difference| with the per-pair period (M,), velocity distance (NaN-propagating) and 1 − attribute accuracy."""
    g_t, p_t = gt.translation[gt_index], pred.translation[pred_index]
    trans = norm2(p_t[:, 0] - g_t[:, 0], p_t[:, 1] - g_t[:, 1])
    g_s, p_s = gt.size[gt_index], pred.size[pred_index]
    smallest = np.minimum(g_s, p_s)
    intersection = smallest[:, 0] * smallest[:, 1] * smallest[:, 2]
    union = g_s[:, 0] * g_s[:, 1] * g_s[:, 2] + p_s[:, 0] * p_s[:, 1] * p_s[:, 2] - intersection
    scale = 1 - intersection / union
    orient = yaw_difference(quaternion_yaw(gt.rotation[gt_index]), quaternion_yaw(pred.rotation[pred_index]), periods)
    g_v, p_v = gt.velocity[gt_index], pred.velocity[pred_index]
    vel = norm2(p_v[:, 0] - g_v[:, 0], p_v[:, 1] - g_v[:, 1])
    g_a, p_a = gt.attribute_index[gt_index], pred.attribute_index[pred_index]
    accuracy = np.where(g_a == NO_ATTRIBUTE, np.nan, (g_a == p_a).astype(float))
    by_name = {"trans_err": trans, "scale_err": scale, "orient_err": orient, "vel_err": vel,
               "attr_err": 1 - accuracy}
    return np.stack([by_name[m] for m in TP_METRIC_NAMES])


def evaluate_pass(gt: BoxSet, pred: BoxSet, config: EvalConfig) -> PassResult:
    """Evaluate filtered GT and predictions whose ``sample_index`` refer to the same sample list.

    ``pred`` must be in the submission's concatenation order (samples in ``results`` order, boxes in list order):
    that order breaks score ties.
    """
    classes = config.class_names
    n_classes, thresholds = len(classes), np.asarray(config.dist_ths, dtype=np.float64)
    n_samples = len(gt.sample_tokens)
    curves = CurveSet.empty(n_classes, thresholds.shape[0])
    order = class_rank_order(pred.class_index, pred.score)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    match = greedy_match(gt.class_index * n_samples + gt.sample_index, gt.translation[:, :2],
                         pred.class_index * n_samples + pred.sample_index, rank, pred.translation[:, :2], thresholds)
    periods = np.array([config.yaw_period(c) for c in classes], dtype=np.float64)
    gt_counts = np.bincount(gt.class_index, minlength=n_classes)
    pred_counts = np.bincount(pred.class_index, minlength=n_classes)
    class_bounds = np.searchsorted(pred.class_index[order], np.arange(n_classes + 1))
    ranked_match = match[order]
    rank_of_pair, threshold_of_pair = np.nonzero(ranked_match >= 0)
    # Errors once per distinct (prediction, GT) pair; most pairs recur at several thresholds.
    pair_key = ranked_match[rank_of_pair, threshold_of_pair] * order.shape[0] + rank_of_pair
    distinct, slot = np.unique(pair_key, return_inverse=True)
    distinct_rank = distinct % order.shape[0]
    distinct_errors = match_errors(gt, pred, distinct // order.shape[0], order[distinct_rank],
                                   periods[pred.class_index[order[distinct_rank]]])
    for t in range(thresholds.shape[0]):
        matched = ranked_match[:, t] >= 0
        in_pass = threshold_of_pair == t
        pairs = rank_of_pair[in_pass]
        errors = distinct_errors[:, slot[in_pass]]
        pair_bounds = np.searchsorted(pairs, class_bounds)
        for c in range(n_classes):
            lo, hi = class_bounds[c], class_bounds[c + 1]
            fill_curves(curves, c, t, matched[lo:hi], pred.score[order[lo:hi]],
                        errors[:, pair_bounds[c]:pair_bounds[c + 1]], int(gt_counts[c]))
    label_aps = np.array([[average_precision(curves.precision[c, t], config.min_recall, config.min_precision)
                           for t in range(thresholds.shape[0])] for c in range(n_classes)])
    tp_slot = config.dist_ths.index(config.dist_th_tp)
    label_tp = np.array([[np.nan if metric in config.nan_metrics.get(cls, ()) else
                          tp_error(curves.errors[c, tp_slot, m], curves.confidence[c, tp_slot], config.min_recall)
                          for m, metric in enumerate(TP_METRIC_NAMES)] for c, cls in enumerate(classes)])
    return PassResult(curves=curves, label_aps=label_aps, label_tp_errors=label_tp, gt_counts=gt_counts,
                      pred_counts=pred_counts)
