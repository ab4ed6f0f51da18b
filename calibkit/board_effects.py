"""Real-photo effects on simulator board renders (``calibkit synth-board``): what costs detections on real photos.

Each effect is a pure function of an 8-bit image (H, W) or (H, W, 3) and its parameters; :func:`apply_effects`
chains them in the order light meets a camera (image circle, vignetting and uneven light, lens blur, sensor noise,
8-bit quantisation, JPEG compression), drawing every random quantity from ``rng`` so that a seed fixes the bytes.
Lens-relative effects (circle, vignetting) act on each lens image of a dual-fisheye frame (W = 2H) separately.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np

from calibkit.cli_support import atomic_write_bytes, atomic_write_text

EFFECTS_SEED_TAG = 0xEFFEC7


@dataclasses.dataclass(frozen=True)
class Effects:
    blur_px: float = 0.0  # Gaussian blur sigma, px
    vignetting: float = 0.0  # brightness lost at the image-circle edge, 0-1 (gain 1 - v * (r / R)^2)
    uneven_light: float = 0.0  # peak relative brightness change of a linear gradient in a random direction, 0-1
    noise: float = 0.0  # sensor noise standard deviation, grey levels
    jpeg_quality: int = 0  # JPEG round trip at this quality (1-100); 0: none
    circle: float = 0.0  # image-circle radius as a share of half the lens image's shorter side; 0: none

    def any(self) -> bool:
        return any(value != 0 for value in dataclasses.asdict(self).values())


def _lens_radius(height: int, width: int):
    """Per pixel (H, W): distance from its lens image's centre relative to half that image's shorter side."""
    lens_width = height if width == 2 * height else width
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    cols = cols % lens_width
    return np.hypot(rows - (height - 1) / 2, cols - (lens_width - 1) / 2) / (min(height, lens_width) / 2)


def _per_channel(gain: np.ndarray, image: np.ndarray) -> np.ndarray:
    return gain if image.ndim == 2 else gain[..., None]


def image_circle(image: np.ndarray, circle: float) -> np.ndarray:
    """``image`` black outside the image circle of relative radius ``circle``, so boards near it are cut."""
    inside = _lens_radius(*image.shape[:2]) <= circle
    return image * _per_channel(inside, image)


def vignetting(image: np.ndarray, strength: float) -> np.ndarray:
    """``image`` (float) times ``1 - strength * r^2`` (r = relative lens radius, clipped to 1)."""
    gain = 1 - strength * np.minimum(_lens_radius(*image.shape[:2]), 1.0) ** 2
    return image * _per_channel(gain, image)


def uneven_light(image: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    """``image`` (float) times ``1 + strength * g``, g a linear ramp from -1 to 1 along a random direction."""
    height, width = image.shape[:2]
    angle = rng.uniform(0, 2 * np.pi)
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    ramp = (cols - (width - 1) / 2) * np.cos(angle) + (rows - (height - 1) / 2) * np.sin(angle)
    return image * _per_channel(1 + strength * ramp / np.abs(ramp).max(), image)


def jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    """8-bit ``image`` after a JPEG encode and decode at ``quality``."""
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.imdecode(encoded, cv2.IMREAD_UNCHANGED if image.ndim == 3 else cv2.IMREAD_GRAYSCALE)


def apply_effects(image: np.ndarray, effects: Effects, rng: np.random.Generator) -> np.ndarray:
    """8-bit ``image`` (H, W) or (H, W, 3) with ``effects`` applied (random draws from ``rng``)."""
    result = image.astype(np.float64)
    if effects.circle:
        result = image_circle(result, effects.circle)
    if effects.vignetting:
        result = vignetting(result, effects.vignetting)
    if effects.uneven_light:
        result = uneven_light(result, effects.uneven_light, rng)
    if effects.blur_px:
        result = cv2.GaussianBlur(result, (0, 0), effects.blur_px)
    if effects.noise:
        result = result + _per_channel(rng.normal(0, effects.noise, result.shape[:2]), result)
    result = np.clip(np.round(result), 0, 255).astype(np.uint8)
    return jpeg(result, effects.jpeg_quality) if effects.jpeg_quality else result


def check_effects(effects: Effects) -> str:
    """Why ``effects`` are invalid, naming the option ("" when they are valid)."""
    if effects.blur_px < 0 or effects.noise < 0:
        return "--blur and --noise must not be negative"
    if not (0 <= effects.vignetting < 1 and 0 <= effects.uneven_light < 1):
        return "--vignetting and --uneven-light must lie in [0, 1)"
    if not (effects.jpeg_quality == 0 or 1 <= effects.jpeg_quality <= 100):
        return f"--jpeg must be a quality from 1 to 100, got {effects.jpeg_quality}"
    if effects.circle < 0:
        return f"--circle must be positive, got {effects.circle}"
    return ""


def apply_to_board_set(folder: Path, effects: Effects, seed: int) -> None:
    """Apply ``effects`` to every view of the ``synth-board`` set in ``folder`` (each view's draws seeded by
    ``seed`` and its index) and record them in its ``synthetic_ground_truth.json``; files rewritten atomically."""
    truth_file = folder / "synthetic_ground_truth.json"
    truth = json.loads(truth_file.read_text())
    for index, view in enumerate(truth["views"]):
        path = folder / view["file"]
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, EFFECTS_SEED_TAG]))
        image = apply_effects(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), effects, rng)
        atomic_write_bytes(path, cv2.imencode(".png", image)[1].tobytes())
    truth["effects"] = dataclasses.asdict(effects)
    atomic_write_text(truth_file, json.dumps(truth) + "\n")
