"""OCam calibration from checkerboard corners: linear start at the image centre, then joint refinement."""
from __future__ import annotations

import numpy as np

from calibkit.errors import CalibrationError
from calibkit.fit.ocam_linear import linear_ocam
from calibkit.fit.ocam_refine import OCamFit, refine_ocam
from calibkit.models.ocam import OCam

MIN_VIEWS = 3


def fit_ocam(board: np.ndarray, pixels: np.ndarray, width: int, height: int, order: int = 4,
             centre=None, loss: str = "huber", weights=None) -> OCamFit:
    """Calibrate an OCam model from ``pixels`` (V, M, 2) (u = column, v = row) of ``board`` points (M, 3), z = 0.

    Needs no initial guess: the centre starts at the image centre (or ``centre`` = (u, v)), the polynomial and the
    poses come from Scaramuzza's linear method; ``invpol`` is fitted over the observed field of view.  ``weights``
    (V, M), relative inverse standard deviations of the corners, weight the joint refinement's residuals.
    """
    pixels = np.asarray(pixels, dtype=float)
    board = np.asarray(board, dtype=float)
    if pixels.ndim != 3 or pixels.shape[1:] != (len(board), 2):
        raise CalibrationError(f"corners: expected shape (views, {len(board)}, 2), got {pixels.shape}")
    if len(pixels) < MIN_VIEWS:
        raise CalibrationError(f"corners: {len(pixels)} usable views found, at least {MIN_VIEWS} are needed")
    if np.any(np.abs(board[:, 2]) > 1e-12):
        raise CalibrationError("board: points must lie in the z = 0 plane")
    u0, v0 = centre if centre is not None else ((width - 1) / 2, (height - 1) / 2)
    sensor_views = [np.stack([view[:, 1] - v0, view[:, 0] - u0], axis=1) for view in pixels]
    ss, rotations, translations = linear_ocam(board[:, :2], sensor_views, order)
    start = OCam(ss=ss, invpol=(), xc=v0, yc=u0, c=1.0, d=0.0, e=0.0, width=width, height=height)
    fit = refine_ocam(start, rotations, translations, board, pixels, order=order, loss=loss, weights=weights)
    observed, fold = _radii(fit.camera, pixels)
    if fold < observed:
        start_observed, start_fold = _radii(start, pixels)
        start_state = "also" if start_fold < start_observed else "not"
        raise CalibrationError(f"corners: the OCam fit (RMS {fit.rms_px:.3g} px) is no valid lens for them: its valid "
                               f"radius (image corner or fold of the incidence angle) ends at {fold:.0f} px, the "
                               f"corners reach {observed:.0f} px (the linear start was {start_state} invalid); check "
                               "--pattern, --square and that each image shows one whole board")
    fit.camera = fit.camera.with_fitted_invpol(rho_limit=min(1.05 * observed, fold))
    return fit


def _radii(camera: OCam, pixels: np.ndarray) -> tuple[float, float]:
    """Largest observed sensor radius of ``pixels`` and ``camera``'s largest valid radius."""
    x, y = camera._sensor_from_pixel(pixels[..., 0], pixels[..., 1])
    return float(np.max(np.hypot(x, y))), camera.rho_max
