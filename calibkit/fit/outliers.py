"""Hard outlier rules of the fit (docs/cameras.md §4.6): which corners and views a fit's residuals reject.

After the robust (Huber) fit, a corner is rejected when its residual exceeds ``CORNER_SIGMAS`` robust standard
deviations of the kept corners' residuals (and ``MIN_CORNER_LIMIT_PX``); a view when more than ``MAX_CORNER_SHARE`` of its corners are, or when
its RMS over the corners left exceeds both ``VIEW_FACTOR`` times the median view RMS and that median plus
``VIEW_EXCESS_PX``; the fit is then repeated.  The limits are those of the first fit and stay fixed over the
rounds, so that the spread shrinking as outliers leave does not reject ever more.
"""
from __future__ import annotations

import dataclasses

import numpy as np

CORNER_SIGMAS = 5.0
MIN_CORNER_LIMIT_PX = 0.1  # a corner this close to the fit is never rejected (noise-free renders: sigma ~0.005 px)
VIEW_FACTOR = 3.0
VIEW_EXCESS_PX = 0.1  # views within this of the median are kept however small the median (noise-free renders)
MAX_CORNER_SHARE = 0.1  # a view with more rejected corners than this share is rejected whole
RAYLEIGH_MEDIAN = 1.1774  # median of the length of a 2-D standard normal vector


def view_rms(residuals: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """RMS (V,) px over the kept corners ``kept`` (V, M) of residuals (V, M, 2)."""
    squared = np.sum(residuals ** 2, axis=-1)
    return np.sqrt(np.sum(squared * kept, 1) / np.maximum(kept.sum(1), 1))


def corner_sigma(residuals: np.ndarray, kept: np.ndarray) -> float:
    """Robust per-axis standard deviation (px) of the kept corners' residuals (V, M, 2): median length / 1.1774."""
    return float(np.median(np.linalg.norm(residuals, axis=-1)[kept])) / RAYLEIGH_MEDIAN


@dataclasses.dataclass(frozen=True)
class Limits:
    sigma_px: float  # robust per-axis standard deviation of the corner residuals
    corner_px: float  # residual length beyond which a corner is rejected
    view_px: float  # RMS over its kept corners beyond which a view is rejected


def limits(residuals: np.ndarray, kept: np.ndarray) -> Limits:
    """The rejection limits of residuals (V, M, 2) with kept corners ``kept`` (V, M); the view limit is taken
    over the corners left once those beyond the corner limit are out."""
    sigma = corner_sigma(residuals, kept)
    corner_px = max(CORNER_SIGMAS * sigma, MIN_CORNER_LIMIT_PX)
    rms = view_rms(residuals, kept & (np.linalg.norm(residuals, axis=-1) <= corner_px))
    return Limits(sigma, corner_px, view_limit(rms))


def view_limit(rms: np.ndarray) -> float:
    """RMS (px) above which a view of per-view RMS values ``rms`` (V,) is rejected."""
    median = float(np.median(rms))
    return max(VIEW_FACTOR * median, median + VIEW_EXCESS_PX)


def rejections(residuals: np.ndarray, kept: np.ndarray, limit: Limits) -> tuple[np.ndarray, np.ndarray, list]:
    """(rejected corners (V, M), rejected views (V,), one reason text per view) of residuals (V, M, 2) with kept
    corners ``kept`` (V, M) under ``limit``; a view's text describes its rejection, or its corners' limit."""
    corners = kept & (np.linalg.norm(residuals, axis=-1) > limit.corner_px)
    share = corners.sum(1) / np.maximum(kept.sum(1), 1)
    rms = view_rms(residuals, kept & ~corners)
    views = (share > MAX_CORNER_SHARE) | (rms > limit.view_px)
    texts = []
    for index in range(len(residuals)):
        if share[index] > MAX_CORNER_SHARE:
            texts.append(f"view: {corners[index].sum()} of {kept[index].sum()} corners beyond "
                         f"{CORNER_SIGMAS:g} sigma ({limit.corner_px:.3f} px)")
        elif views[index]:
            texts.append(f"view: RMS {rms[index]:.3f} px > {limit.view_px:.3f} px (the larger of {VIEW_FACTOR:g} x "
                         f"the median and the median + {VIEW_EXCESS_PX:g} px)")
        else:
            texts.append(f"residual beyond {CORNER_SIGMAS:g} sigma ({limit.corner_px:.3f} px)")
    return corners, views, texts
