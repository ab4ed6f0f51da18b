"""``--images crop WxH``: stored images are source windows, the recorded window reproduces the source geometry
through calibkit's ray tables, box centres land on the same pixels, the devkit loads the store, re-runs are
byte-identical and a crop larger than a source image stops with one line naming the camera."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from converters_store import devkit_verdict, ground_truth_submission, records_of, tables, to_sensor
from pyquaternion import Quaternion
from test_converters_reliability import snapshot

import calibkit
from converters.cli import main as convertkit

# dataset -> (version, crop WxH of the quarter-scale replica's images, cameras)
CASES = {"kitti360": ("v1.0-kitti360", (220, 80), ("CAM_LEFT", "CAM_RIGHT")),
         "fisheye3dod": ("v1.0-fisheye3dod", (200, 96), ("CAM_BACK", "CAM_FRONT", "CAM_LEFT", "CAM_RIGHT")),
         "dur360bev": ("v1.0-dur360bev", (96, 48), ("CAM_BACK", "CAM_FRONT"))}


def convert_cropped(dataset: str, replica: Path, out: Path) -> None:
    width, height = CASES[dataset][1]
    assert convertkit([dataset, str(replica), str(out), "--quiet", "--images", "crop", f"{width}x{height}"]) == 0


@pytest.fixture(scope="module")
def cropped_kitti360(kitti360_replica, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cropped") / "kitti360"
    convert_cropped("kitti360", kitti360_replica, out)
    return out


def camera_pairs(full: Path, cropped: Path, dataset: str):
    """(channel, sample token, full records, cropped records) of every camera reading, matched by sample."""
    version, _, channels = CASES[dataset]
    t_full, t_crop = tables(full, version), tables(cropped, version)
    for channel in channels:
        full_records, crop_records = records_of(t_full, channel), records_of(t_crop, channel)
        assert sorted(full_records) == sorted(crop_records) and full_records
        for sample in sorted(full_records):
            yield channel, sample, full_records[sample], crop_records[sample]


def check_windows(full: Path, cropped: Path, dataset: str) -> None:
    """Stored image = the recorded window of the uncropped store's image; records match the window."""
    size = CASES[dataset][1]
    for channel, _, (sd_full, _, cs_full), (sd_crop, _, cs_crop) in camera_pairs(full, cropped, dataset):
        record = cs_crop["camera_model"]["image_crop"]
        x0, y0, w, h = record["window"]
        assert (w, h) == size == (sd_crop["width"], sd_crop["height"])
        assert record["source_size"] == [sd_full["width"], sd_full["height"]]
        assert {k: v for k, v in cs_crop["camera_model"].items() if k != "image_crop"} == cs_full["camera_model"]
        shift = np.array([[0, 0, x0], [0, 0, y0], [0, 0, 0]])
        np.testing.assert_allclose(cs_crop["camera_intrinsic"], np.array(cs_full["camera_intrinsic"]) - shift,
                                   rtol=0, atol=1e-12)
        source = cv2.imread(str(full / sd_full["filename"]), cv2.IMREAD_UNCHANGED)
        stored = cv2.imread(str(cropped / sd_crop["filename"]), cv2.IMREAD_UNCHANGED)
        assert not (cropped / sd_crop["filename"]).is_symlink()
        assert stored.dtype == source.dtype and np.array_equal(stored, source[y0:y0 + h, x0:x0 + w]), channel


def test_cropped_images_are_source_windows_with_matching_records(kitti360_store, cropped_kitti360):
    check_windows(kitti360_store, cropped_kitti360, "kitti360")


@pytest.mark.parametrize("dataset", ["fisheye3dod", "dur360bev"])
def test_other_datasets_crop_the_same_way(dataset, request, tmp_path):
    replica, store = request.getfixturevalue(f"{dataset}_replica"), request.getfixturevalue(f"{dataset}_store")
    convert_cropped(dataset, replica, tmp_path / "cropped")
    check_windows(store, tmp_path / "cropped", dataset)


def test_window_is_centred_on_the_horizon(cropped_kitti360):
    """The window's centre column looks level (zero elevation in the ego frame) at its middle row."""
    for channel, _, _, (_, _, cs) in camera_pairs(cropped_kitti360, cropped_kitti360, "kitti360"):
        camera = calibkit.camera_from_dict(cs["camera_model"])
        record = cs["camera_model"]["image_crop"]
        x0, y0, w, h = record["window"]
        assert x0 + w / 2 == pytest.approx(camera.width / 2, abs=1)
        table = calibkit.ray_table(camera, image_size=record["source_size"], crop=record["window"], cache_dir=False)
        elevation = (np.asarray(table.rays[:, w // 2]) @ Quaternion(cs["rotation"]).rotation_matrix.T)[:, 2]
        level_row = np.flatnonzero(np.diff(np.sign(elevation)))
        assert len(level_row) == 1 and abs(level_row[0] + 0.5 - h / 2) <= 1, channel


def test_box_centres_land_on_the_same_object_pixels(kitti360_store, cropped_kitti360):
    """Each box centre projected with the full model lands on the cropped pixel whose ray (calibkit.ray_table of the
    recorded window) points at it, and that pixel is the uncropped image's pixel."""
    annotations = tables(cropped_kitti360, "v1.0-kitti360")["sample_annotation"]
    checked = 0
    for channel, sample, (sd_full, pose, cs_full), (sd_crop, _, cs_crop) in \
            camera_pairs(kitti360_store, cropped_kitti360, "kitti360"):
        camera = calibkit.camera_from_dict(cs_crop["camera_model"])
        record = cs_crop["camera_model"]["image_crop"]
        x0, y0, w, h = record["window"]
        table = calibkit.ray_table(camera, image_size=record["source_size"], crop=record["window"], cache_dir=False)
        rays = np.asarray(table.rays).reshape(-1, 3)
        source = cv2.imread(str(kitti360_store / sd_full["filename"]), cv2.IMREAD_UNCHANGED)
        stored = cv2.imread(str(cropped_kitti360 / sd_crop["filename"]), cv2.IMREAD_UNCHANGED)
        for annotation in (a for a in annotations if a["sample_token"] == sample):
            centre, _ = to_sensor(annotation["translation"], annotation["rotation"], pose, cs_full)
            uv, valid = camera.project(centre[None])
            if not valid[0]:
                continue
            u, v = np.rint(uv[0]).astype(int)
            if not (x0 <= u < x0 + w and y0 <= v < y0 + h):
                continue
            best = int(np.argmax(rays @ (centre / np.linalg.norm(centre))))
            assert abs(best % w - (u - x0)) <= 1 and abs(best // w - (v - y0)) <= 1
            assert np.array_equal(stored[v - y0, u - x0], source[v, u])
            checked += 1
    assert checked > 20


def test_devkit_loads_the_cropped_store_and_reruns_are_identical(kitti360_replica, cropped_kitti360, tmp_path):
    assert convertkit(["check", str(cropped_kitti360)]) == 0
    t = tables(cropped_kitti360, "v1.0-kitti360")
    ranges = {name: 50 for name in (c["name"] for c in t["category"])}
    submission = ground_truth_submission(t, "kitti360_val", 1, ranges)
    answer = devkit_verdict(cropped_kitti360, "v1.0-kitti360", "kitti360_val", submission, ranges,
                            [a["name"] for a in t["attribute"]])
    assert answer["tables"]["sample_data"] == len(t["sample_data"])
    assert answer["metrics"]["mean_ap"] == pytest.approx(1.0, abs=1e-12)
    convert_cropped("kitti360", kitti360_replica, tmp_path / "again")
    assert snapshot(tmp_path / "again", False) == snapshot(cropped_kitti360, False)


def test_crop_larger_than_the_source_names_the_camera(kitti360_replica, tmp_path, capsys):
    assert convertkit(["kitti360", str(kitti360_replica), str(tmp_path / "out"), "--quiet", "--images", "crop",
                       "400x80"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "image_02.yaml (CAM_LEFT)" in error and "400x80" in error
    assert not list((tmp_path / "out").glob("*/sample.json"))


@pytest.mark.parametrize("argument", [["crop"], ["crop", "704"], ["crop", "0x256"], ["link", "704x256"],
                                      ["resize"]])
def test_bad_images_argument_exits_2(kitti360_replica, tmp_path, argument, capsys):
    assert convertkit(["kitti360", str(kitti360_replica), str(tmp_path / "out"), "--quiet", "--images",
                       *argument]) == 2
    assert "--images" in capsys.readouterr().err



@pytest.mark.parametrize("window", [[0, 0, 220, 81], [200, 0, 220, 80], [0, 0, 220, 80.0]])
def test_check_finds_a_wrong_crop_record(cropped_kitti360, tmp_path, window, capsys):
    store = tmp_path / "store"
    shutil.copytree(cropped_kitti360, store, symlinks=True)
    path = store / "v1.0-kitti360" / "calibrated_sensor.json"
    rows = json.loads(path.read_text())
    next(r for r in rows if "camera_model" in r)["camera_model"]["image_crop"]["window"] = window
    path.write_text(json.dumps(rows))
    assert convertkit(["check", str(store)]) == 1
    errors = capsys.readouterr().err
    assert "image_crop" in errors or "differ from the camera's image" in errors
