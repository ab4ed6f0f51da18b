"""``fit-ocam`` / ``fit-mei`` end to end: images -> corners -> per-lens fit -> calibration files and report.

Corners, residuals and poses are in each lens's upright pixels / OpenCV camera frame; dual-fisheye corners are
mapped back to the stored frame only for the report.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

import calibkit
from calibkit.cli_support import UserError, atomic_write_text
from calibkit.errors import CalibrationError
from calibkit.fit.corner_refine import refine_corners, window_radii
from calibkit.fit.corners import board_points, detect_corners
from calibkit.fit.images import collect_images, read_grey
from calibkit.fit.dual import BACK_TO_BACK, LENSES, rig_from_shared_views, split_dual
from calibkit.fit.mei import fit_mei
from calibkit.fit.ocam import MIN_VIEWS, fit_ocam
from calibkit.fit.report import write_report
from calibkit.models.ocam import polynomial, polynomial_derivative

OCAM_TO_OPENCV = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # native OCam axes -> OpenCV
OUTLIER_VIEW_FACTOR = 3.0  # a view whose RMS exceeds this multiple of the median is reported
OUTLIER_CORNER_SIGMAS = 5.0
REFINE_PASSES = 2  # model-based corner refinement followed by a refit, after the fit on cv2.cornerSubPix corners
DEFAULT_ORDER = 4  # OCam taylor order of the fits that drive the corner refinement
ORDER_CHOICES = (3, 4, 5, 6)  # taylor orders compared when none is given
INVPOL_TOLERANCES_PX = (0.01, 0.001, 0.0001)  # invpol fit tolerances tried until the polynomial is monotonic


@dataclasses.dataclass
class LensResult:
    name: str  # "camera", "front" or "rear"
    camera: calibkit.CameraModel
    files: list  # image file of each used view
    pixels: np.ndarray  # (V, M, 2) detected corners, upright pixels
    residuals: np.ndarray  # (V, M, 2) fitted minus detected
    rms_px: float
    per_view_rms_px: np.ndarray  # (V,)
    parameter_names: list
    parameter_std: np.ndarray
    converged: bool
    rejected: list  # (file, reason) of the images without a usable board
    methods: list  # detection method of each used view
    order: int | None = None  # OCam taylor order (None for MEI)
    weights: np.ndarray | None = None  # (V, M) corner weights of the OCam fit (None: unweighted)

    @property
    def outlier_views(self) -> list:
        limit = OUTLIER_VIEW_FACTOR * float(np.median(self.per_view_rms_px))
        return [f for f, rms in zip(self.files, self.per_view_rms_px) if rms > limit]

    @property
    def outlier_corners(self) -> list:
        """(file, corner index) of residuals beyond OUTLIER_CORNER_SIGMAS robust standard deviations."""
        norm = np.linalg.norm(self.residuals, axis=-1)
        sigma = 1.4826 * float(np.median(norm)) / 1.1774  # median of a 2-D Rayleigh is 1.1774 sigma
        views, corners = np.nonzero(norm > OUTLIER_CORNER_SIGMAS * max(sigma, 1e-9))
        return [(self.files[v], int(c)) for v, c in zip(views, corners)]


def detect_all(files, pattern, dual: bool, fov_deg: float, progress: bool = True):
    """Per lens, a list of (file, Detection); and the upright lens size (W, H)."""
    detections = {lens: [] for lens in (LENSES if dual else ("camera",))}
    size = approx = None
    for path in tqdm(files, desc="corners", unit="image", disable=not progress):
        grey = read_grey(path, size)
        if size is None:
            size = (grey.shape[1], grey.shape[0])
        halves = split_dual(grey) if dual else {"camera": grey}
        if approx is None:
            height, width = next(iter(halves.values())).shape
            approx = calibkit.OCam.equidistant(width, height, fov_deg)
        for lens, image in halves.items():
            detections[lens].append((path, detect_corners(image, pattern, approx)))
    return detections, (approx.width, approx.height)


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


def _lens_image(path, name: str) -> np.ndarray:
    grey = read_grey(path)
    return grey if name == "camera" else split_dual(grey)[name]


def choose_order(board, pixels, size, weights=None, known=None):
    """(order, fit): the OCam taylor order of ``ORDER_CHOICES`` with the lowest Bayesian information criterion
    ``N ln(RSS / N) + k ln N`` on corners ``pixels`` (V, M, 2) (N residual components, k parameters; fits weighted
    by ``weights`` (V, M), RSS unweighted) and its fit; ``known`` {order: fit} holds fits already made on the same
    corners and weights."""
    fits = dict(known or {})
    for order in ORDER_CHOICES:
        if order not in fits:
            try:
                fits[order] = fit_ocam(board, pixels, *size, order=order, weights=weights)
            except CalibrationError:
                continue
    count = pixels.size
    scores = {order: count * np.log(fit.rms_px ** 2 / 2) + (len(fit.parameter_names) + 6 * len(pixels))
              * np.log(count) for order, fit in fits.items() if order in ORDER_CHOICES}
    if not scores:
        raise CalibrationError(f"corners: no OCam order of {ORDER_CHOICES} gives a valid lens")
    best = min(scores, key=scores.get)
    return best, fits[best]


def fit_lens(name, model, detections, board, pattern, size, order, fov_deg) -> LensResult:
    """Fit ``model`` ("ocam" or "mei") to the accepted detections of one lens, refining the corners on the
    fitted model (:mod:`calibkit.fit.corner_refine`) and refitting ``REFINE_PASSES`` times (OCam: weighted by the
    square root of each corner's refinement window radius, :func:`window_radii`); ``order`` None picks the OCam
    order by :func:`choose_order` on the refined corners."""
    used = [(path, d) for path, d in detections if d.corners is not None]
    rejected = [(path, d.reason) for path, d in detections if d.corners is None]
    if len(used) < MIN_VIEWS:
        raise UserError(f"{name}: {len(used)} usable board views found in {len(detections)} images, at least "
                        f"{MIN_VIEWS} are needed")
    pixels = np.array([d.corners for _, d in used])
    working = order or DEFAULT_ORDER
    fit, camera, residuals = _fit_model(model, board, pixels, size, working)
    images = [_lens_image(path, name) for path, _ in used]
    weights = None
    for _ in range(REFINE_PASSES):
        pixels = np.array([refine_corners(image, view, pattern, camera) for image, view in zip(images, pixels)])
        if model == "ocam":
            radii = np.array([window_radii(view, pattern, camera) for view in pixels])
            weights = np.sqrt(radii / np.mean(radii))  # RMS 1
        fit, camera, residuals = _fit_model(model, board, pixels, size, working, weights)
    if model == "ocam":
        if order is None:
            order, fit = choose_order(board, pixels, size, weights, {working: fit})
            camera, residuals = fit.camera, _ocam_residuals(fit, board, pixels)
        camera = full_range_invpol(camera, fov_deg, pixels)
    else:
        order = None
    squared = np.sum(residuals ** 2, axis=-1)
    return LensResult(name, camera, [p for p, _ in used], pixels, residuals, float(np.sqrt(squared.mean())),
                      np.sqrt(squared.mean(1)), list(fit.parameter_names), np.asarray(fit.parameter_std),
                      bool(fit.converged), rejected, [d.method for _, d in used], order, weights)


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
    """rig.json content: front_from_rear from boards seen whole by both lenses (their refined corners), else the
    nominal layout."""
    cameras = {lens: results[lens].camera for lens in LENSES}
    refined = {lens: dict(zip(results[lens].files, results[lens].pixels)) for lens in LENSES}
    shared = [(corners, refined["rear"][path]) for path, corners in refined["front"].items() if path in refined["rear"]]
    document = {"frame": "front_from_rear maps rear-lens camera points (OpenCV axes) into the front lens's frame",
                "views_seen_by_both": len(shared)}
    if (pattern[0] + pattern[1]) % 2 == 0 and shared:
        reason = "the board is symmetric under a half turn, so shared views cannot be matched corner to corner"
    elif shared:
        matrix, spread = rig_from_shared_views(cameras, board, shared)
        document.update(source="boards seen by both lenses", front_from_rear=matrix.tolist(),
                        rotation_spread_deg=[float(s) for s in spread])
        return document
    else:
        reason = "no board was seen whole by both lenses"
    document.update(source=f"nominal back-to-back lenses ({reason})", front_from_rear=BACK_TO_BACK.tolist())
    return document


def run(paths, pattern, square: float, model: str = "ocam", dual: bool = False, fov_deg: float = 200.0,
        order: int | None = 4, out: Path = Path("calibration"), progress: bool = True) -> list[LensResult]:
    """Calibrate the lens (or both lenses of a dual-fisheye camera) from checkerboard images into ``out``
    (``order`` None: the OCam order is chosen per lens, :func:`choose_order`)."""
    out = Path(out)
    files = collect_images(paths)
    board = board_points(pattern, square)
    detections, size = detect_all(files, pattern, dual, fov_deg, progress)
    results = {lens: fit_lens(lens, model, found, board, pattern, size, order, fov_deg)
               for lens, found in detections.items()}
    rig = estimate_rig(results, board, pattern) if dual else None
    out.mkdir(parents=True, exist_ok=True)
    write_outputs(out, model, list(results.values()), rig)
    write_report(out, model, list(results.values()), rig)
    return list(results.values())
