"""fit-extrinsics plumbing: --init, scan/image pairing (by stem and by timestamp), scan checks, overlays and
report.html."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import calibkit
from calibkit.cli import main
from calibkit.cli_support import UserError
from calibkit.extrinsics.commands import parse_init
from calibkit.extrinsics.frames import pair_frames, read_scan
from calibkit.extrinsics.overlay import project_points
from calibkit.extrinsics.rigid import rotation_angle_deg
from calibkit.extrinsics.time_pairing import pair_by_time
from converters.synth.kitti360 import timestamp_text
from test_calibkit_extrinsics_correspondences import observed_pairs


def test_init_is_the_camera_pose_in_the_lidar_frame():
    camera_from_lidar = parse_init("1.5,-0.2,0.8,-90,0,-90")
    # a camera 1.5 m ahead looking along LiDAR +x: its optical axis z is LiDAR x, its x axis (right) is LiDAR -y
    lidar_from_camera = np.linalg.inv(camera_from_lidar)
    np.testing.assert_allclose(lidar_from_camera[:3, 3], [1.5, -0.2, 0.8])
    np.testing.assert_allclose(lidar_from_camera[:3, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(lidar_from_camera[:3, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(lidar_from_camera[:3, 1], [0, 0, -1], atol=1e-12)
    with pytest.raises(UserError, match="six numbers"):
        parse_init("1,2,3")


def _write_scan(path, points):
    records = np.concatenate([points, np.ones((len(points), 1))], axis=1).astype("<f4")
    path.write_bytes(records.tobytes())


def test_pairing_by_stem_and_scan_checks(tmp_path):
    (tmp_path / "scans").mkdir()
    (tmp_path / "images").mkdir()
    for stem in ("0000000001", "0000000002"):
        _write_scan(tmp_path / "scans" / f"{stem}.bin", np.ones((3, 3)))
        cv2.imwrite(str(tmp_path / "images" / f"{stem}.png"), np.zeros((4, 4, 3), np.uint8))
    frames = pair_frames([tmp_path / "scans"], [[tmp_path / "images"]])
    assert [f.name for f in frames] == ["0000000001", "0000000002"]
    assert frames[1].images[0].name == "0000000002.png"
    _write_scan(tmp_path / "scans" / "0000000003.bin", np.ones((3, 3)))
    with pytest.raises(UserError, match="0000000003.bin: no image"):
        pair_frames([tmp_path / "scans"], [[tmp_path / "images"]])
    _write_scan(tmp_path / "nan.bin", np.array([[1.0, np.nan, 2.0]]))
    with pytest.raises(UserError, match="nan.bin: points: 1 of 1 records are NaN"):
        read_scan(tmp_path / "nan.bin")
    (tmp_path / "short.bin").write_bytes(b"\0" * 10)
    with pytest.raises(UserError, match="short.bin: truncated"):
        read_scan(tmp_path / "short.bin")


def test_fit_with_frames_writes_overlays_and_report(tmp_path, capsys):
    camera = calibkit.OCam.equidistant(400, 400, 200.0, order=6)
    camera_file = tmp_path / "camera.json"
    calibkit.save_camera(camera, camera_file)
    truth = calibkit.extrinsics.rigid.from_vector(np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2]))
    points, pixels = observed_pairs(camera, truth, 30, 0.2, np.random.default_rng(3))
    (tmp_path / "pairs.json").write_text(json.dumps(
        {"pairs": [{"pixel": p.tolist(), "lidar": q.tolist()} for p, q in zip(pixels, points)]}))
    _write_scan(tmp_path / "000010.bin", points)
    cv2.imwrite(str(tmp_path / "000010.png"), np.full((400, 400, 3), 128, np.uint8))
    out = tmp_path / "out"
    assert main(["fit-extrinsics", "--camera", str(camera_file), "--pairs", str(tmp_path / "pairs.json"),
                 "--lidar", str(tmp_path / "000010.bin"), "--images", str(tmp_path / "000010.png"),
                 "--out", str(out)]) == 0
    document = json.loads((out / "extrinsics.json").read_text())
    fitted = np.array(document["cameras"][0]["camera_from_lidar"]["matrix"])
    assert rotation_angle_deg(fitted, truth) < 0.1
    overlay = cv2.imread(str(out / "overlay_camera_000010.png"))
    drawn, _ = project_points(camera, fitted, points)
    assert len(drawn) == len(points)
    assert overlay.shape[1] > camera.width  # the range colour bar on the right
    changed = np.any(overlay[:, :camera.width] != 128, axis=2)
    for u, v in np.rint(drawn).astype(int):  # every point is drawn where the fit projects it
        assert changed[v, u]
    assert changed.mean() < 0.05
    report = (out / "report.html").read_text()
    assert "overlay_camera_000010.png" in report and "Per-frame consistency" in report


def test_rig_needs_one_image_folder_per_camera(tmp_path, capsys):
    camera_file = tmp_path / "camera.json"
    calibkit.save_camera(calibkit.OCam.equidistant(64, 64, 180.0, order=4), camera_file)
    assert main(["fit-extrinsics", "--camera", str(camera_file), str(camera_file), "--lidar", str(tmp_path),
                 "--images", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "one image folder per camera" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def _stamped_folder(root, sensor, data, names, stamps_ns, write):
    """KITTI-360 layout: ``root/sensor/data/<files>`` and ``root/sensor/timestamps.txt`` (None: an empty line)."""
    folder = root / sensor / data
    folder.mkdir(parents=True)
    for name in names:
        write(folder / name)
    (root / sensor / "timestamps.txt").write_text(
        "".join(("" if stamp is None else timestamp_text(stamp)) + "\n" for stamp in stamps_ns))
    return folder


def _stamped_frames(tmp_path, image_offsets_ms, image_dropped=None):
    """Four scans 100 ms apart and four images of other file names at the given offsets (ms) from them."""
    base = 1_369_731_962_826_409_000
    scans = _stamped_folder(tmp_path, "velodyne_points", "data", [f"{i:010d}.bin" for i in range(4)],
                            [base + i * 100_000_000 for i in range(4)],
                            lambda path: _write_scan(path, np.ones((3, 3))))
    stamps = [base + i * 100_000_000 + int(offset * 1e6) for i, offset in enumerate(image_offsets_ms)]
    if image_dropped is not None:
        stamps[image_dropped] = None
    images = _stamped_folder(tmp_path, "image_02", "data_rgb", [f"img_{i + 7:02d}.png" for i in range(4)], stamps,
                             lambda path: cv2.imwrite(str(path), np.zeros((4, 4, 3), np.uint8)))
    return scans, images


def test_pairing_by_timestamp(tmp_path):
    # images 48 ms after their scans (KITTI-360's trigger offset); the third image's stamp is missing, so its scan
    # stays unpaired: its nearest image is then the fourth, 52 ms away, beyond the 50 ms default
    scans, images = _stamped_frames(tmp_path, [48, 47, 48, 49], image_dropped=2)
    frames, notes = pair_by_time([scans], [[images]], 0.05)
    assert [(f.name, f.images[0].name) for f in frames] == [("0000000000", "img_07.png"), ("0000000001", "img_08.png"),
                                                              ("0000000003", "img_10.png")]
    assert len(notes) == 2 and "1 scan(s) pair with no image" in notes[1] and "0000000002.bin" in notes[1]
    assert "1 image(s) of camera 1 pair with no scan" in notes[0] and "img_09.png" in notes[0]
    with pytest.raises(UserError, match="no scan pairs with an image of camera 1 by timestamp within 20 ms "
                                        r"\(nearest: 47 ms\)"):
        pair_by_time([scans], [[images]], 0.02)


def test_an_image_pairs_with_one_scan_only(tmp_path):
    # every image stamp lies 60 ms after a scan, so each image is nearest to two scans (40 and 60 ms away)
    scans, images = _stamped_frames(tmp_path, [60, 60, 60, 60])
    frames, notes = pair_by_time([scans], [[images]], 0.05)
    assert [(f.name, f.images[0].name) for f in frames] == [("0000000001", "img_07.png"), ("0000000002", "img_08.png"),
                                                              ("0000000003", "img_09.png")]
    assert "0000000000.bin" in notes[-1]


def test_timestamps_that_do_not_pair_exit_2(tmp_path, capsys):
    camera_file = tmp_path / "camera.json"
    calibkit.save_camera(calibkit.OCam.equidistant(64, 64, 180.0, order=4), camera_file)
    scans, images = _stamped_frames(tmp_path, [48, 48, 48, 48])
    (tmp_path / "velodyne_points" / "timestamps.txt").write_text(
        "".join((tmp_path / "velodyne_points" / "timestamps.txt").read_text().splitlines(True)[:3]))
    command = ["fit-extrinsics", "--camera", str(camera_file), "--method", "targetless", "--init=0,0,0,0,0,0",
               "--lidar", str(scans), "--images", str(images), "--timestamps", "--out", str(tmp_path / "out")]
    assert main(command) == 2
    error = capsys.readouterr().err
    assert "velodyne_points/timestamps.txt: 3 timestamps for 4 scan files in" in error and error.count("\n") == 1
    (tmp_path / "velodyne_points" / "timestamps.txt").unlink()
    assert main(command) == 2
    error = capsys.readouterr().err
    assert "data: no timestamps.txt in this folder or beside it" in error and error.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_overlay_blends_the_points_and_appends_a_range_colour_bar():
    from matplotlib import colormaps

    from calibkit.extrinsics.overlay import MAX_DEPTH_M, draw_overlay

    camera = calibkit.Pinhole(300.0, 300.0, 320.0, 240.0, 640, 480)
    image = np.full((480, 640, 3), 200, np.uint8)
    drawn = draw_overlay(image, camera, np.eye(4), np.array([[0.0, 0.0, MAX_DEPTH_M]]), radius=3, opacity=0.5)
    assert drawn.shape[0] == 480 and drawn.shape[1] > 640
    dot = np.array(colormaps["turbo"](1.0)[:3][::-1]) * 255  # BGR of the farthest range
    np.testing.assert_allclose(drawn[240, 320], 0.5 * dot + 0.5 * 200, atol=2)  # half dot, half image
    assert (drawn[10, :600] == 200).all()  # away from the point the image is untouched
    bar = drawn[:, 640:]
    column = bar[:, 10].astype(float)
    np.testing.assert_allclose(column[29], np.array(colormaps["turbo"](1.0)[:3][::-1]) * 255, atol=12)  # far at the top
    np.testing.assert_allclose(column[468], np.array(colormaps["turbo"](0.0)[:3][::-1]) * 255, atol=12)  # near at the bottom
