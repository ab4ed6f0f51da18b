"""Real-photo effects of ``calibkit synth-board``: each one measured on the image it changes, and the same seed
giving the same bytes."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import calibkit
from calibkit.board_effects import Effects, apply_effects, image_circle, jpeg
from calibkit.cli import main

RNG = np.random.default_rng(0)


def checkerboard(height=120, width=240, square=10) -> np.ndarray:
    j, i = np.mgrid[0:height, 0:width] // square
    return np.where((i + j) % 2 == 0, 40, 220).astype(np.uint8)


def flat(height=120, width=240, level=200) -> np.ndarray:
    return np.full((height, width), level, np.uint8)


def test_blur_removes_high_frequencies():
    sharp = checkerboard()
    blurred = apply_effects(sharp, Effects(blur_px=1.5), RNG)
    energy = [cv2.Laplacian(image.astype(np.float64), cv2.CV_64F).var() for image in (sharp, blurred)]
    assert energy[1] < energy[0] / 5


def test_vignetting_darkens_each_lens_image_towards_its_circle_edge():
    image = apply_effects(flat(), Effects(vignetting=0.4), RNG).astype(float)  # dual layout: two 120 px lenses
    for centre in (60, 180):
        assert image[60, centre - 1:centre + 1].mean() == pytest.approx(200, abs=1)
        assert image[60, centre - 60] == pytest.approx(200 * (1 - 0.4), abs=2)  # r = 1 at the side's middle


def test_uneven_light_is_a_ramp_of_the_given_strength():
    image = apply_effects(flat(level=150), Effects(uneven_light=0.3), np.random.default_rng(4)).astype(float)
    assert image.max() == pytest.approx(150 * 1.3, abs=2) and image.min() == pytest.approx(150 * 0.7, abs=2)
    assert np.abs(np.diff(image, 2, axis=1)).max() <= 2  # linear: no second differences beyond rounding


def test_noise_has_the_given_standard_deviation():
    noisy = apply_effects(flat(level=128), Effects(noise=4.0), np.random.default_rng(1)).astype(float)
    assert np.std(noisy - 128) == pytest.approx(4.0, rel=0.05) and abs(np.mean(noisy - 128)) < 0.1


def test_jpeg_loses_more_at_lower_quality():
    image = checkerboard()
    errors = [np.abs(jpeg(image, quality).astype(float) - image).mean() for quality in (95, 30)]
    assert 0 < errors[0] < errors[1]
    assert np.array_equal(apply_effects(image, Effects(jpeg_quality=30), RNG), jpeg(image, 30))


def test_image_circle_blacks_out_what_lies_beyond_it():
    image = image_circle(flat().astype(float), 0.8)
    rows, cols = np.mgrid[0:120, 0:240]
    radius = np.hypot(rows - 59.5, cols % 120 - 59.5) / 60
    assert np.all(image[radius > 0.8] == 0) and np.all(image[radius <= 0.8] == 200)


def test_synth_board_effects_are_applied_and_deterministic_for_a_seed(tmp_path):
    source = tmp_path / "camera.json"
    calibkit.EUCM(80.0, 80.0, 99.5, 74.5, 0.6, 1.1, 200, 150).save(source)
    options = ["--blur", "0.8", "--vignetting", "0.3", "--uneven-light", "0.2", "--noise", "3", "--jpeg", "80",
               "--circle", "0.9"]
    outputs = {}
    for name, seed, extra in (("a", "3", options), ("b", "3", options), ("c", "4", options), ("plain", "3", [])):
        outputs[name] = tmp_path / name
        assert main(["synth-board", str(source), str(outputs[name]), "--views", "2", "--pattern", "5x4",
                     "--square", "0.05", "--seed", seed, *extra]) == 0
    for view in ("view_000.png", "view_001.png"):
        a, b, c, plain = (cv2.imread(str(outputs[k] / view), cv2.IMREAD_GRAYSCALE).astype(float)
                          for k in ("a", "b", "c", "plain"))
        assert np.array_equal(a, b) and not np.array_equal(a, c)
        assert a[:5, :20].mean() < 5  # the image corners lie outside the circle: black but for sensor noise
        assert np.abs(a - plain).mean() > 3
    truth = json.loads((outputs["a"] / "synthetic_ground_truth.json").read_text())
    assert truth["effects"]["jpeg_quality"] == 80 and truth["effects"]["circle"] == 0.9
    assert main(["synth-board", str(source), str(tmp_path / "bad"), "--views", "1", "--pattern", "5x4", "--square",
                 "0.05", "--jpeg", "101"]) == 2
