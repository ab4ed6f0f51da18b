"""Dur360BEV replica: layout read the way the official loader reads it, Ouster layout and destaggering."""
from __future__ import annotations

import json

import calibkit
import cv2
import numpy as np
import pytest

from converters.cli import main as convertkit
from converters.synth.dur360bev import Dur360bevWriter

SEED, FRAMES, SCALE = 4, 2, 0.25


@pytest.fixture(scope="module")
def replica(tmp_path_factory):
    out = tmp_path_factory.mktemp("dur") / "Dur360BEV_Dataset"
    assert convertkit(["synth", "dur360bev", str(out), "--frames", str(FRAMES), "--seed", str(SEED),
                       "--scale", str(SCALE), "--quiet"]) == 0
    return out


def test_layout_timestamps_and_splits(replica):
    counts = set()
    for modality, suffix in (("image", ".png"), ("ouster_points", ".bin"), ("labels", ".txt"), ("oxts", ".txt")):
        lines = (replica / modality / "timestamps.txt").read_text().splitlines()
        files = sorted((replica / modality / "data").iterdir())
        assert len(files) == len(lines) and all(f.suffix == suffix and len(f.name) == 10 + len(suffix) for f in files)
        counts.add(len(lines))
    assert counts == {FRAMES}
    for path in (replica / "oxts" / "data").iterdir():
        lat, lon, alt, roll, pitch, yaw = map(float, path.read_text().splitlines()[0].split())
        assert 54.7292 < lat < 54.7835 and -1.5930 < lon < -1.5029
    split = json.loads((replica / "metadata" / "dataset_indices.json").read_text())
    assert sorted(split["train_indices"] + split["test_indices"]) == list(range(FRAMES)) and split["test_indices"]
    assert not list(replica.rglob("*.pkl"))


def test_ouster_organised_layout_and_destaggering(replica):
    meta = json.loads((replica / "metadata" / "os1.json").read_text())
    rows, cols = meta["data_format"]["pixels_per_column"], meta["data_format"]["columns_per_frame"]
    shift = np.array(meta["data_format"]["pixel_shift_by_row"])
    assert rows == 128 and len(shift) == 128 and meta["lidar_mode"] == f"{cols}x10"
    cloud = np.fromfile(replica / "ouster_points" / "data" / "0000000000.bin", dtype=np.float32)
    image = cloud.reshape(rows, cols, 9)     # GetLidarImages: (H, W, fields)
    valid = image[..., 8] > 0
    assert valid.mean() > 0.5
    np.testing.assert_array_equal(image[..., 6], np.arange(rows)[:, None] * np.ones(cols))   # ring
    np.testing.assert_allclose(image[..., 8][valid] / 1000, np.linalg.norm(image[..., :3][valid], axis=1), atol=0.02)
    far = valid & (image[..., 8] > 5000)

    def column_spread(img, mask):
        azimuth = np.degrees(np.arctan2(img[..., 1], img[..., 0]))
        spread = []
        for c in range(cols):
            a = azimuth[mask[:, c], c]
            if a.size > 20 and np.ptp(a) < 180:
                spread.append(np.ptp(a))
        return np.median(spread)

    destagger = (np.arange(cols)[None, :] + cols - shift[:, None]) % cols      # column c <- staggered column
    image_d = np.take_along_axis(image, destagger[..., None], axis=1)
    far_d = np.take_along_axis(far, destagger, axis=1)
    assert column_spread(image_d, far_d) < 0.3 < 5.0 < column_spread(image, far)
    altitude = np.degrees(np.arcsin(image[..., 2][far] / np.linalg.norm(image[..., :3][far], axis=1)))
    expected = np.array(meta["beam_altitude_angles"])[np.nonzero(far)[0]]
    np.testing.assert_allclose(altitude, expected, atol=0.3)


def test_dual_fisheye_halves_and_labels_match_the_scene(replica):
    writer = Dur360bevWriter(SEED, FRAMES, SCALE)
    stored = cv2.imread(str(replica / "image" / "data" / "0000000001.png"))[..., ::-1]
    height, width = stored.shape[:2]
    assert width == 2 * height == 2 * round(640 * SCALE)
    scan, halves = writer.simulate(1)
    left = cv2.rotate(np.ascontiguousarray(stored[:, :height]), cv2.ROTATE_90_CLOCKWISE)        # pre_dualfisheye
    right = cv2.rotate(np.ascontiguousarray(stored[:, height:]), cv2.ROTATE_90_COUNTERCLOCKWISE)
    np.testing.assert_array_equal(left, halves["left"].image)
    np.testing.assert_array_equal(right, halves["right"].image)
    truth = json.loads((replica / "synthetic_ground_truth.json").read_text())
    lens = calibkit.camera_from_dict(truth["calibration"]["lens"])
    lines = (replica / "labels" / "data" / "0000000001.txt").read_text().splitlines()
    boxes = truth["frames"][1]["boxes"]
    assert len(lines) == len(boxes) > 0
    hits = 0
    for line, box in zip(lines, boxes):
        kind, dz, dy, dx, x, y, z, yaw = line.split()      # get_label order
        np.testing.assert_allclose([float(dx), float(dy), float(dz)], box["size_lwh"], atol=1e-3)
        np.testing.assert_allclose([float(x), float(y), float(z)], box["center_lidar"], atol=1e-3)
        if box["kind"] not in ("car", "parked_car", "van", "bus", "truck"):
            continue
        for name, side in truth["calibration"]["lens_side"].items():
            lidar_from_lens = np.array(truth["calibration"]["lidar_from_lens"][name])
            point = lidar_from_lens[:3, :3].T @ (np.array(box["center_lidar"]) - lidar_from_lens[:3, 3])
            (u, v), ok = lens.project(point)
            if ok and np.degrees(np.arccos(point[2] / np.linalg.norm(point))) < 101:
                owner = halves[side].instance[int(round(v)), int(round(u))]
                depth = halves[side].depth[int(round(v)), int(round(u))]
                assert owner == box["actor"] or depth < np.linalg.norm(point) - 0.5, (name, box)
                hits += owner == box["actor"]
    assert hits >= 2


def test_same_seed_gives_identical_bytes(replica, tmp_path):
    again = tmp_path / "again"
    assert convertkit(["synth", "dur360bev", str(again), "--frames", str(FRAMES), "--seed", str(SEED),
                       "--scale", str(SCALE), "--quiet"]) == 0
    assert (again / "md5sums.txt").read_bytes() == (replica / "md5sums.txt").read_bytes()
