"""Choice of the OCam taylor order on held-out views (docs/cameras.md §4.6).

Each candidate order is fitted on some views and scored by the pixel RMS of the others, where only the held-out
views' poses are fitted: even views against odd ones and back, and the views reaching least far from the centre
against the outer third (``OUTER_SHARE``), which measures how the curve extrapolates past the boards it was fitted
on.  The lowest order whose held-out RMS over the three is within ``ORDER_TOLERANCE`` of the best is chosen, so
a marginal gain does not buy a curve that bends where no board was seen.  A choice at the top of the range
widens the range by ``WIDEN_STEP`` orders up to ``MAX_ORDER``, and a note says so.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np

from calibkit.errors import CalibrationError
from calibkit.fit.ocam import MIN_VIEWS, fit_ocam
from calibkit.fit.parallel import parallel_map
from calibkit.fit.pose import pose_from_rays, refine_pose

ORDER_CHOICES = (3, 4, 5, 6)  # taylor orders compared first
MAX_ORDER = 10
FALLBACK_ORDER = 4  # with fewer than 2 * MIN_VIEWS views
WIDEN_STEP = 2
ORDER_TOLERANCE = 0.05  # relative: held-out RMS this close to the best counts as equally good
MAX_VIEWS = 24  # views the choice is made on (evenly spaced in the given order when there are more)
OUTER_SHARE = 1 / 3  # views held out as the outermost (largest corner radius from the image centre)


@dataclasses.dataclass(frozen=True)
class OrderChoice:
    order: int
    held_out_rms_px: dict  # {order: held-out RMS px over both halves}
    notes: list  # warnings about the choice (range widened, top of the range)


def held_out_rms(camera, board: np.ndarray, pixels: np.ndarray, kept: np.ndarray) -> tuple[float, int]:
    """(sum of squared residuals px², residual count) over the kept corners ``kept`` (V, M) of views ``pixels``
    (V, M, 2) when only each view's pose is fitted for ``camera`` (inf when a corner has no ray)."""
    total, count = 0.0, 0
    for view, mask in zip(pixels, kept):
        rays, valid = camera.unproject(view[mask])
        if not np.all(valid):
            return float("inf"), 1
        _, residual = refine_pose(camera, board[mask], view[mask], pose_from_rays(board[mask, :2], rays))
        total, count = total + float(np.sum(residual ** 2)), count + len(residual)
    return total, count


def _score(task, board, pixels, size, weights):
    """Held-out (sum of squares, count) of one (order, training views (T,), held-out views (H,)) task."""
    order, train, held = task
    try:
        fit = fit_ocam(board, pixels[train], *size, order=order, weights=weights[train])
    except CalibrationError:
        return float("inf"), 1
    return held_out_rms(fit.camera, board, pixels[held], weights[held] > 0)


def choose_order(board, pixels, size, weights=None, progress: bool = False, workers: int | None = None) -> OrderChoice:
    """The OCam order for corners ``pixels`` (V, M, 2) of ``board`` (M, 3) in an image of ``size`` (W, H), fits
    weighted by ``weights`` (V, M) (0: corner left out), by held-out RMS (even / odd views, inner / outer views)."""
    weights = np.ones(pixels.shape[:2]) if weights is None else np.asarray(weights, dtype=float)
    if len(pixels) > MAX_VIEWS:  # an evenly spread subset decides as well, at a fraction of the fits' cost
        subset = np.unique(np.linspace(0, len(pixels) - 1, MAX_VIEWS).round().astype(int))
        pixels, weights = pixels[subset], weights[subset]
    halves = (np.arange(0, len(pixels), 2), np.arange(1, len(pixels), 2))
    reach = np.max(np.linalg.norm(pixels - (np.array(size) - 1) / 2, axis=-1), axis=1)
    by_reach = np.argsort(reach)
    inner = int(round(len(pixels) * (1 - OUTER_SHARE)))
    splits = [halves, halves[::-1], (np.sort(by_reach[:inner]), np.sort(by_reach[inner:]))]
    if min(map(len, halves)) < MIN_VIEWS:
        return OrderChoice(FALLBACK_ORDER, {}, [f"{len(pixels)} views are too few to choose the order on held-out "
                                                f"views (at least {2 * MIN_VIEWS}); order {FALLBACK_ORDER} used"])
    score = functools.partial(_score, board=board, pixels=pixels, size=size, weights=weights)
    scores, notes, orders = {}, [], list(ORDER_CHOICES)
    while True:
        tasks = [(order, train, held) for order in orders if order not in scores for train, held in splits]
        results = parallel_map(score, tasks, "order selection", progress, workers)
        for order in orders:
            if order not in scores:
                parts = [r for (o, _, _), r in zip(tasks, results) if o == order]
                scores[order] = float(np.sqrt(sum(s for s, _ in parts) / sum(n for _, n in parts)))
        finite = {order: rms for order, rms in scores.items() if np.isfinite(rms)}
        if not finite:
            raise CalibrationError(f"corners: no OCam order of {min(orders)}-{max(orders)} gives a valid lens")
        best = min(finite.values())
        chosen = min(order for order, rms in finite.items() if rms <= (1 + ORDER_TOLERANCE) * best)
        if chosen < max(orders):
            return OrderChoice(chosen, scores, notes)
        if max(orders) >= MAX_ORDER:
            notes.append(f"order {chosen} is the highest allowed ({MAX_ORDER}); the lens may need another model")
            return OrderChoice(chosen, scores, notes)
        wider = list(range(max(orders) + 1, min(max(orders) + WIDEN_STEP, MAX_ORDER) + 1))
        notes.append(f"order {chosen} was at the top of the orders tried ({min(orders)}-{max(orders)}); "
                     f"widened to {wider[-1]}")
        orders += wider
