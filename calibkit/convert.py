"""Refit one camera model to another (``calibkit convert-model``) by least squares over the source's field of view.

Rays and pixels are sampled on a grid over the source image; the target model's parameters minimise the pixel
reprojection error of those rays (``scipy.optimize.least_squares``).  The report gives the pixel RMS and maximum
and the largest angle between source and target rays.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import least_squares

from calibkit.errors import CalibrationError
from calibkit.models import EUCM, MEI, CameraModel, DoubleSphere, KannalaBrandt, OCam, Pinhole
from calibkit.models.ocam import fit_direct_polynomial

INVALID_RESIDUAL_PX = 100.0


@dataclasses.dataclass(frozen=True)
class ConversionReport:
    rms_px: float
    max_px: float
    max_angle_deg: float
    samples: int
    max_incidence_deg: float
    outside_domain: int

    def summary(self) -> str:
        text = (f"{self.samples} rays up to {self.max_incidence_deg:.1f} deg off-axis: RMS {self.rms_px:.4f} px, "
                f"max {self.max_px:.4f} px, max angle {self.max_angle_deg:.5f} deg")
        if self.outside_domain:
            text += f"; {self.outside_domain} rays fall outside the fitted model's domain (excluded above)"
        return text


def sample_field_of_view(camera: CameraModel, grid: int = 64):
    """Pixels ``(N, 2)`` on a ``grid x grid`` lattice over the image and their unit rays ``(N, 3)``, valid only."""
    u = np.linspace(0, camera.width - 1, grid)
    v = np.linspace(0, camera.height - 1, grid)
    pixels = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    rays, valid = camera.unproject(pixels)
    return pixels[valid], rays[valid]


def _focal_and_centre(camera: CameraModel):
    """Principal point and small-angle focal lengths ``(fx, fy)`` of any model (pixels per radian)."""
    centre, valid = camera.project(np.array([0.0, 0.0, 1.0]))
    if not valid:
        raise CalibrationError(f"{camera.model}: the optical axis does not project into the model's domain")
    angle = 1e-3
    (ux, _), _ = camera.project(np.array([math.sin(angle), 0.0, math.cos(angle)]))
    (_, vy), _ = camera.project(np.array([0.0, math.sin(angle), math.cos(angle)]))
    return centre, (ux - centre[0]) / angle, (vy - centre[1]) / angle


def _initial_candidates(target: str, source: CameraModel, pixels, rays, order: int):
    """Starting models; several where the model's parameters are strongly correlated (MEI xi, DS xi)."""
    (cx, cy), fx, fy = _focal_and_centre(source)
    size = {"width": source.width, "height": source.height}
    if target == "kb":
        return [KannalaBrandt(fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0, **size)]
    if target == "ds":
        return [DoubleSphere(fx * (1 + xi), fy * (1 + xi), cx, cy, xi, 0.5, **size) for xi in (-0.5, 0.0, 0.5)]
    if target == "eucm":
        return [EUCM(fx, fy, cx, cy, 0.5, 1.0, **size)]
    if target == "mei":
        return [MEI(xi, 0.0, 0.0, 0.0, 0.0, (1 + xi) * fx, (1 + xi) * fy, cx, cy, **size, tangential=False)
                for xi in (0.5, 1.0, 2.0, 3.0)]
    if target == "pinhole":
        return [Pinhole(fx, fy, cx, cy, **size)]
    if target == "ocam":
        return [_linear_ocam(cx, cy, pixels, rays, **size, order=order)]
    raise CalibrationError(f"--to: unknown target model {target!r}")


def _linear_ocam(cx, cy, pixels, rays, width, height, order=4):
    """Direct polynomial by linear least squares with the centre fixed and no stretch (Scaramuzza's start)."""
    x, y = pixels[:, 1] - cy, pixels[:, 0] - cx  # native sensor coordinates (row, column)
    rho = np.hypot(x, y)
    keep = rho > 1e-6
    n = np.hypot(rays[keep, 0], rays[keep, 1])
    ss = fit_direct_polynomial(rho[keep], -rays[keep, 2] / n * rho[keep], order)  # f(rho) = rho * z_native / n
    return OCam(ss=ss, invpol=(), xc=cy, yc=cx, c=1.0, d=0.0, e=0.0, width=width, height=height)


_FREE = {
    "kb": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
    "ds": ("fx", "fy", "cx", "cy", "xi", "alpha"),
    "eucm": ("fx", "fy", "cx", "cy", "alpha", "beta"),
    "mei": ("xi", "k1", "k2", "gamma1", "gamma2", "u0", "v0"),
    "pinhole": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
}


_BOUNDS = {  # parameters with a bounded domain; the rest are free
    "ds": {"xi": (-1.0, 1.0), "alpha": (0.0, 1.0)},
    "eucm": {"alpha": (0.0, 1.0), "beta": (1e-6, np.inf)},
    "mei": {"xi": (0.0, np.inf)},
}


def _bounds(target: str, size: int):
    low, high = np.full(size, -np.inf), np.full(size, np.inf)
    if target == "ocam":
        high[0] = -1e-9  # a0 < 0
        return low, high
    for index, name in enumerate(_FREE[target]):
        if name in ("fx", "fy", "gamma1", "gamma2"):
            low[index] = 1e-6
        low[index], high[index] = _BOUNDS.get(target, {}).get(name, (low[index], high[index]))
    return low, high


def _vector(model: CameraModel, target: str) -> np.ndarray:
    if target == "ocam":
        return np.array([model.ss[0], *model.ss[2:], model.xc, model.yc, model.c, model.d, model.e])
    return np.array([getattr(model, name) for name in _FREE[target]], dtype=float)


def _model(vector, template: CameraModel, target: str) -> CameraModel:
    if target == "ocam":
        n = len(template.ss) - 1
        ss = (vector[0], 0.0, *vector[1:n])
        xc, yc, c, d, e = vector[n:]
        return template.replace(ss=ss, xc=xc, yc=yc, c=c, d=d, e=e)
    return template.replace(**dict(zip(_FREE[target], map(float, vector))))


def _pixel_residuals(vector, template, target, pixels, rays):
    try:
        model = _model(vector, template, target)
    except CalibrationError:
        return np.full(2 * len(pixels), INVALID_RESIDUAL_PX)
    uv, valid = model.project(rays)
    return np.where(valid[:, None], uv - pixels, INVALID_RESIDUAL_PX).ravel()


def _angular_residuals(vector, template, target, pixels, rays):
    """Root-free OCam residual: incidence angle of each pixel's ray minus the source's, scaled to pixels."""
    model = _model(vector, template, target)
    x, y = model._sensor_from_pixel(pixels[:, 0], pixels[:, 1])
    rho = np.hypot(x, y)
    incidence = np.arctan2(rho, -np.polyval(model.ss[::-1], rho))
    azimuth = np.arctan2(x, y) - np.arctan2(rays[:, 1], rays[:, 0])
    target_incidence = np.arccos(np.clip(rays[:, 2], -1, 1))
    scale = -template.ss[0]  # pixels per radian near the axis (fixed, so that the scale cannot shrink)
    return np.concatenate([(incidence - target_incidence) * scale,
                           np.angle(np.exp(1j * azimuth)) * np.sin(target_incidence) * scale])


def convert_model(source: CameraModel, target: str, grid: int = 64, order: int = 4, fov_deg: float | None = None):
    """Fit a ``target`` model ("mei", "ocam", "kb", "ds", "eucm", "pinhole") to ``source``: ``(model, report)``.

    ``order`` is the OCam taylor order (4 gives the five coefficients that OCamCalib and GA-HF expect);
    ``fov_deg`` limits the fit to rays within half that angle of the axis (default: every valid pixel; a
    pinhole target is limited to 120°)."""
    pixels, rays = sample_field_of_view(source, grid)
    if target == "pinhole":  # a pinhole cannot see beyond 90°; fit the central part that it represents well
        fov_deg = min(fov_deg or 120.0, 120.0)
    if fov_deg is not None:
        keep = rays[:, 2] >= math.cos(math.radians(fov_deg / 2))
        pixels, rays = pixels[keep], rays[keep]
    if len(pixels) < 20:
        raise CalibrationError(f"{source.model}: too few valid pixels to fit a {target} model")
    best = None
    for template in _initial_candidates(target, source, pixels, rays, order):
        residuals = _angular_residuals if target == "ocam" else _pixel_residuals
        start = _vector(template, target)
        low, high = _bounds(target, start.size)
        result = least_squares(residuals, np.clip(start, low + 1e-9, high - 1e-9), bounds=(low, high),
                               x_scale="jac", method="trf", args=(template, target, pixels, rays))
        if best is None or result.cost < best[0].cost:
            best = result, template
    fitted = _model(best[0].x, best[1], target)
    if target == "ocam":
        x, y = fitted._sensor_from_pixel(pixels[:, 0], pixels[:, 1])
        fitted = fitted.with_fitted_invpol(rho_limit=float(np.max(np.hypot(x, y))))
    uv, valid = fitted.project(rays)
    back, back_valid = fitted.unproject(pixels)
    inside = valid & back_valid
    if not inside.any():
        raise CalibrationError(f"{target}: the fit failed: no sampled ray lies inside the fitted model's domain")
    error = np.linalg.norm(uv[inside] - pixels[inside], axis=1)
    angle = np.degrees(np.arctan2(np.linalg.norm(np.cross(back[inside], rays[inside]), axis=1),
                                  np.sum(back[inside] * rays[inside], axis=1)))
    report = ConversionReport(rms_px=float(np.sqrt(np.mean(error ** 2))), max_px=float(np.max(error)),
                              max_angle_deg=float(np.max(angle)), samples=len(pixels),
                              max_incidence_deg=float(np.degrees(np.arccos(np.min(rays[:, 2])))),
                              outside_domain=int(np.sum(~inside)))
    return fitted, report
