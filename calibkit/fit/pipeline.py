"""``fit-ocam`` / ``fit-mei`` end to end: images -> corners -> per-lens fit -> calibration files and report.

Corners, residuals and poses are in each lens's upright pixels / OpenCV camera frame; dual-fisheye corners are
mapped back to the stored frame only for the report.
"""
from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import numpy as np

import calibkit
from calibkit.cli_support import UserError, atomic_write_text
from calibkit.errors import CalibrationError
from calibkit.fit.corner_refine import refine_corners, window_radii
from calibkit.fit.corners import board_points, detect_corners
from calibkit.fit.images import collect_images, read_grey
from calibkit.fit.dual import (BACK_TO_BACK, LENSES, RIG_AGREEMENT_DEG, RIG_AGREEMENT_M, RIG_MIN_AGREEING,
                              agreeing_views, average_transform, shared_view_transforms, split_dual)
from calibkit.fit.mei import fit_mei
from calibkit.fit import outliers
from calibkit.fit.ocam import MIN_VIEWS, fit_ocam
from calibkit.fit.order import choose_order
from calibkit.fit.parallel import parallel_map
from calibkit.fit.report import write_failure_report, write_report
from calibkit.models.ocam import polynomial, polynomial_derivative

OCAM_TO_OPENCV = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # native OCam axes -> OpenCV
REFINE_PASSES = 2  # model-based corner refinement followed by a refit, after the fit on cv2.cornerSubPix corners
DEFAULT_ORDER = 4  # OCam taylor order of the fits that drive the corner refinement
REJECTION_ROUNDS = 3  # most hard-rejection refits (each after the corners and views it rejects are removed)
INVPOL_TOLERANCES_PX = (0.01, 0.001, 0.0001)  # invpol fit tolerances tried until the polynomial is monotonic


@dataclasses.dataclass
class LensResult:
    name: str  # "camera", "front" or "rear"
    camera: calibkit.CameraModel
    files: list  # image file of each used view
    pixels: np.ndarray  # (V, M, 2) detected corners, upright pixels
    residuals: np.ndarray  # (V, M, 2) fitted minus detected
    rms_px: float  # over the kept corners
    per_view_rms_px: np.ndarray  # (V,) over each view's kept corners
    parameter_names: list
    parameter_std: np.ndarray
    converged: bool
    rejected: list  # (file, reason) of the images without a usable board
    methods: list  # detection method of each used view
    order: int | None = None  # OCam taylor order (None for MEI)
    weights: np.ndarray | None = None  # (V, M) corner weights of the OCam fit, 0 for a rejected corner (None: MEI)
    dropped: list = dataclasses.field(default_factory=list)  # (file, reason) of the views and corners removed
    notes: list = dataclasses.field(default_factory=list)  # warnings about the fit (order at the range edge)

    @property
    def kept(self) -> np.ndarray:
        """(V, M) corners in the final fit."""
        return np.ones(self.pixels.shape[:2], bool) if self.weights is None else self.weights > 0

    def _still_rejected(self):
        return outliers.rejections(self.residuals, self.kept, outliers.limits(self.residuals, self.kept))

    @property
    def outlier_views(self) -> list:
        """Used views the outlier rules would still reject (only with ``--keep-outliers``)."""
        return [f for f, out in zip(self.files, self._still_rejected()[1]) if out]

    @property
    def outlier_corners(self) -> list:
        """(file, corner index) of kept corners the outlier rules would still reject."""
        views, corners = np.nonzero(self._still_rejected()[0])
        return [(self.files[v], int(c)) for v, c in zip(views, corners)]


class InsufficientViews(UserError):
    """Too few usable board views for one lens."""

    def __init__(self, lens: str, found: int, images: int, report: Path | None = None):
        where = "" if report is None else f" (why each image was rejected: {report})"
        super().__init__(f"{lens}: {found} usable board views found in {images} images, at least {MIN_VIEWS} are "
                         f"needed{where}")


def _detect_file(path, pattern, dual: bool, fov_deg: float, size) -> dict:
    """{lens: Detection} of one image file (``size`` = expected (W, H) of the whole frame)."""
    grey = read_grey(path, size)
    halves = split_dual(grey) if dual else {"camera": grey}
    height, width = next(iter(halves.values())).shape
    approx = calibkit.OCam.equidistant(width, height, fov_deg)
    found = {lens: detect_corners(image, pattern, approx) for lens, image in halves.items()}
    return {lens: dataclasses.replace(d, image=halves[lens]) if d.corners is not None else d
            for lens, d in found.items()}


def detect_all(files, pattern, dual: bool, fov_deg: float, progress: bool = True, workers: int | None = None):
    """Per lens, a list of (file, Detection); and the upright lens size (W, H).  Images are read and searched in
    parallel (:func:`parallel_map`), each frame once for both lenses."""
    first = read_grey(files[0])
    size = (first.shape[1], first.shape[0])
    task = functools.partial(_detect_file, pattern=pattern, dual=dual, fov_deg=fov_deg, size=size)
    found = parallel_map(task, list(files), "corners", progress, workers)
    detections = {lens: [(path, per_file[lens]) for path, per_file in zip(files, found)] for lens in found[0]}
    return detections, ((size[1], size[1]) if dual else size)


def _ocam_residuals(fit, board, pixels):
    points = np.einsum("vij,mj->vmi", np.array(fit.rotations), board) + np.array(fit.translations)[:, None]
    uv, _ = fit.camera.project(points @ OCAM_TO_OPENCV.T)
    return uv - pixels


def _fit_model(model, board, pixels, size, order, weights=None):
    """(fit, camera, residuals (V, M, 2)) of ``model`` on corners ``pixels`` (V, M, 2) (OCam: residuals weighted by
    ``weights`` (V, M))."""
    if model == "ocam":
        fit = fit_ocam(board, pixels, *size, order=order, weights=weights)
        return fit, fit.camera, _ocam_residuals(fit, board, pixels)
    fit = fit_mei(board, pixels, *size)
    return fit, fit.camera, fit.residuals


def _refine_view(view, pattern, camera) -> np.ndarray:
    """Model-based refinement of one (lens image (H, W), corners (M, 2)) pair."""
    image, corners = view
    return refine_corners(image, corners, pattern, camera)


def _refined(images, pixels, pattern, camera, desc, progress, workers) -> np.ndarray:
    task = functools.partial(_refine_view, pattern=pattern, camera=camera)
    return np.array(parallel_map(task, list(zip(images, pixels)), desc, progress, workers))


def _reject(files, fit_residuals, kept, in_fit, limit):
    """One round of the outlier rules (:func:`outliers.rejections` under ``limit``) on the views ``in_fit`` (V,)
    bool of residuals ``fit_residuals`` (V, M, 2) with kept corners ``kept`` (V, M): (newly rejected corners
    (V, M), newly rejected views (V,), reasons [(file, text)]); no view is rejected when fewer than MIN_VIEWS would
    be left."""
    views = np.flatnonzero(in_fit)
    corners, bad, reasons = np.zeros_like(kept), np.zeros(len(kept), bool), []
    found_corners, found_views, texts = outliers.rejections(fit_residuals[views], kept[views], limit)
    if in_fit.sum() - found_views.sum() < MIN_VIEWS:
        found_views[:] = False  # too few would be left: keep them, the report still flags them
    corners[views], bad[views] = found_corners & ~found_views[:, None], found_views
    for index, view in enumerate(views):
        if found_views[index]:
            reasons.append((files[view], texts[index]))
        reasons += [(files[view], f"corner {c}: {np.linalg.norm(fit_residuals[view, c]):.2f} px, {texts[index]}")
                    for c in np.flatnonzero(corners[view])]
    return corners, bad, reasons


def reject_outliers(model, board, pixels, size, order, weights, files, first):
    """Remove what the rules of :mod:`calibkit.fit.outliers` reject from the fit ``first`` = (fit, camera,
    residuals (V, M, 2)) of corners ``pixels`` (V, M, 2) with ``weights`` (V, M) (None: MEI) and refit, for up to
    ``REJECTION_ROUNDS`` rounds under the limits of the first fit.  Returns (fit, camera, residuals of the views
    left, views left (V,) bool, kept corners (V, M) bool, [(file, reason)] of what was removed)."""
    fit, camera, residuals = first
    in_fit, kept, dropped = np.ones(len(pixels), bool), np.ones(pixels.shape[:2], bool), []
    limit = outliers.limits(residuals, kept)
    for _ in range(REJECTION_ROUNDS):
        full = np.zeros(pixels.shape[:2] + (2,))
        full[in_fit] = residuals
        corners, views, reasons = _reject(files, full, kept, in_fit, limit)
        if model == "mei":
            corners[:], reasons = False, [r for r in reasons if r[1].startswith("view")]
        if not (corners.any() or views.any()):
            break
        kept &= ~corners
        in_fit &= ~views
        dropped += reasons
        fit, camera, residuals = _fit_model(model, board, pixels[in_fit], size, order,
                                            None if weights is None else weights[in_fit] * kept[in_fit])
    return fit, camera, residuals, in_fit, kept, dropped


def fit_lens(name, model, detections, board, pattern, size, order, fov_deg, keep_outliers: bool = False,
             progress: bool = False, workers: int | None = None) -> LensResult:
    """Fit ``model`` ("ocam" or "mei") to the accepted detections of one lens, refining the corners on the
    fitted model (:mod:`calibkit.fit.corner_refine`) and refitting ``REFINE_PASSES`` times (OCam: weighted by the
    square root of each corner's refinement window radius, :func:`window_radii`); then, unless ``keep_outliers``,
    the corners and views the rules of :mod:`calibkit.fit.outliers` reject are removed and the fit repeated (MEI:
    views only).  ``order`` None picks the OCam order on held-out views (:func:`choose_order`) before the
    rejection, and again after it when a view was removed."""
    used = [(path, d) for path, d in detections if d.corners is not None]
    rejected = [(path, d.reason) for path, d in detections if d.corners is None]
    if len(used) < MIN_VIEWS:
        raise InsufficientViews(name, len(used), len(detections))
    files = [path for path, _ in used]
    pixels = np.array([d.corners for _, d in used])
    images = [d.image for _, d in used]
    working = order or DEFAULT_ORDER
    fit, camera, residuals = _fit_model(model, board, pixels, size, working)
    weights = None
    for number in range(1, REFINE_PASSES + 1):
        pixels = _refined(images, pixels, pattern, camera, f"{name}: refine corners ({number}/{REFINE_PASSES})",
                          progress, workers)
        if model == "ocam":
            radii = np.array([window_radii(view, pattern, camera) for view in pixels])
            weights = np.sqrt(radii / np.mean(radii))  # RMS 1
        fit, camera, residuals = _fit_model(model, board, pixels, size, working, weights)
    notes = []
    if model == "ocam" and order is None:
        choice = choose_order(board, pixels, size, weights, progress, workers)
        working, notes = choice.order, list(choice.notes)
        if working != DEFAULT_ORDER:
            fit, camera, residuals = _fit_model(model, board, pixels, size, working, weights)
    in_fit, kept, dropped = np.ones(len(pixels), bool), np.ones(pixels.shape[:2], bool), []
    if not keep_outliers:
        fit, camera, residuals, in_fit, kept, dropped = reject_outliers(model, board, pixels, size, working,
                                                                        weights, files, (fit, camera, residuals))
    pixels, kept = pixels[in_fit], kept[in_fit]
    weights = None if weights is None else weights[in_fit] * kept
    if model == "ocam" and order is None and not in_fit.all():  # choose again without the views removed
        choice = choose_order(board, pixels, size, weights, progress, workers)
        notes = list(choice.notes)
        if choice.order != working:
            working = choice.order
            fit, camera, residuals = _fit_model(model, board, pixels, size, working, weights)
    if model == "ocam":
        order = working
        camera = full_range_invpol(camera, fov_deg, pixels[kept])
    else:
        order = None
    rms = outliers.view_rms(residuals, kept)
    overall = float(np.sqrt(np.sum(np.sum(residuals ** 2, -1) * kept) / kept.sum()))
    return LensResult(name, camera, [f for f, keep in zip(files, in_fit) if keep], pixels, residuals, overall, rms,
                      list(fit.parameter_names), np.asarray(fit.parameter_std), bool(fit.converged), rejected,
                      [d.method for (_, d), keep in zip(used, in_fit) if keep], order, weights, dropped, notes)


def full_range_invpol(camera: calibkit.OCam, fov_deg: float, pixels) -> calibkit.OCam:
    """Refit ``invpol`` up to the lens's nominal half field of view (or the observed radius, if larger), checked to
    be monotonic there (radius increasing with the incidence angle); a non-monotonic fit is refitted at tighter
    tolerances, and a lens whose fitted model folds before the range ends keeps the range up to the fold."""
    x, y = camera._sensor_from_pixel(pixels[..., 0], pixels[..., 1])
    observed = float(np.max(np.hypot(x, y)))
    theta = np.radians(fov_deg / 2)
    edge, valid = camera.project(np.array([np.sin(theta), 0.0, np.cos(theta)]))
    nominal = 0.0
    if valid:
        ex, ey = camera._sensor_from_pixel(edge[0], edge[1])
        nominal = float(np.hypot(ex, ey))
    limit = min(max(observed * 1.05, nominal), camera.rho_max)
    for tolerance in INVPOL_TOLERANCES_PX:
        fitted = camera.with_fitted_invpol(tolerance, rho_limit=limit)
        if invpol_is_monotonic(fitted, limit):
            return fitted
    raise CalibrationError(f"invpol: no monotonic inverse polynomial up to sensor radius {limit:.1f} px")


def invpol_is_monotonic(camera: calibkit.OCam, rho_limit: float) -> bool:
    """Whether ``camera.invpol`` increases strictly over the incidence angles of sensor radii ``[0, rho_limit]``."""
    rho = np.linspace(0.0, rho_limit, 4000)
    theta = np.arctan2(polynomial(camera.ss, rho), rho)  # OCam's elevation angle, increasing with rho
    slope = polynomial_derivative(camera.invpol, theta)
    return bool(np.all(slope > 0))


def write_outputs(out: Path, model: str, results: list[LensResult], rig: dict | None) -> None:
    """Calibration files: calib_results[_LENS].txt (OCam), camera[_LENS].json, rig.json (dual)."""
    for result in results:
        suffix = "" if result.name == "camera" else f"_{result.name}"
        if model == "ocam":
            result.camera.save(out / f"calib_results{suffix}.txt")
        result.camera.save(out / f"camera{suffix}.json")
    if rig is not None:
        atomic_write_text(out / "rig.json", json.dumps(rig, indent=2) + "\n")


def estimate_rig(results: dict, board, pattern) -> dict:
    """rig.json content: front_from_rear averaged over the boards seen whole by both lenses (their refined
    corners) whose per-view transforms agree (:func:`agreeing_views`), else the nominal layout with the reason."""
    cameras = {lens: results[lens].camera for lens in LENSES}
    refined = {lens: dict(zip(results[lens].files, results[lens].pixels)) for lens in LENSES}
    shared = [(corners, refined["rear"][path]) for path, corners in refined["front"].items() if path in refined["rear"]]
    document = {"frame": "front_from_rear maps rear-lens camera points (OpenCV axes) into the front lens's frame",
                "views_seen_by_both": len(shared)}
    transforms = shared_view_transforms(cameras, board, shared) if shared else np.zeros((0, 4, 4))
    if (pattern[0] + pattern[1]) % 2 == 0 and shared:
        reason = "the board is symmetric under a half turn, so shared views cannot be matched corner to corner"
    elif len(transforms):
        agree, angle, offset = agreeing_views(transforms)
        document.update(views_agreeing=int(agree.sum()))
        if agree.sum() >= max(RIG_MIN_AGREEING, len(transforms) / 2):
            matrix, spread = average_transform(transforms[agree])
            document.update(source="boards seen by both lenses", front_from_rear=matrix.tolist(),
                            rotation_spread_deg=[float(s) for s in spread])
            return document
        reason = (f"the {len(transforms)} boards seen by both lenses disagree on the lens-to-lens pose: only "
                  f"{int(agree.sum())} of them lie within {RIG_AGREEMENT_DEG:g} deg and {RIG_AGREEMENT_M:g} m of "
                  f"their medoid (rotations {np.median(angle):.1f} deg from it in the median, up to "
                  f"{angle.max():.1f} deg); were the two lenses recorded at the same time?")
    else:
        reason = "no board was seen whole by both lenses"
    document.update(source=f"nominal back-to-back lenses ({reason})", front_from_rear=BACK_TO_BACK.tolist(),
                    reason=reason)
    return document


def run(paths, pattern, square: float, model: str = "ocam", dual: bool = False, fov_deg: float = 200.0,
        order: int | None = 4, out: Path = Path("calibration"), progress: bool = True, keep_outliers: bool = False,
        workers: int | None = None) -> list[LensResult]:
    """Calibrate the lens (or both lenses of a dual-fisheye camera) from checkerboard images into ``out``
    (``order`` None: the OCam order is chosen per lens, :func:`choose_order`).  A lens with too few usable views
    still gets a report listing why each image was rejected, then InsufficientViews is raised."""
    out = Path(out)
    files = collect_images(paths)
    board = board_points(pattern, square)
    detections, size = detect_all(files, pattern, dual, fov_deg, progress, workers)
    short = [lens for lens, found in detections.items() if sum(d.corners is not None for _, d in found) < MIN_VIEWS]
    if short:
        out.mkdir(parents=True, exist_ok=True)
        write_failure_report(out, detections, MIN_VIEWS)
        found = sum(d.corners is not None for _, d in detections[short[0]])
        raise InsufficientViews(short[0], found, len(detections[short[0]]), out / "report.html")
    results = {lens: fit_lens(lens, model, found, board, pattern, size, order, fov_deg, keep_outliers, progress,
                              workers) for lens, found in detections.items()}
    rig = estimate_rig(results, board, pattern) if dual else None
    out.mkdir(parents=True, exist_ok=True)
    write_outputs(out, model, list(results.values()), rig)
    write_report(out, model, list(results.values()), rig, progress, fov_deg)
    return list(results.values())
