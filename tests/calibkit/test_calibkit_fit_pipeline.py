"""fit-ocam / fit-mei end to end on simulator board renders: corners vs ground truth, fitted lens vs true lens,
output files, dual-fisheye split and rig, MEI against cv2.omnidir, and the bad-input contract."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.cli_support import ArgumentParser, UserError, run_cli
from calibkit.fit.commands import add_commands
from calibkit.fit.corners import _refine, board_points, canonical_order, detect_corners, detect_rectified
from calibkit.fit.dual import rig_from_shared_views, split_dual, stored_from_upright, upright_from_stored
from calibkit.fit.mei import fit_mei, omnidir_calibrate
from calibkit.fit.pipeline import run
from calibkit.fit.pose import held_out_rms
from converters.synth import board as synth

PATTERN, SQUARE = (9, 6), 0.03


def calibkit_fit(argv) -> int:
    """The calibkit program with only the fit commands registered (as calibkit/cli.py wires them)."""
    def main(arguments):
        parser = ArgumentParser(prog="calibkit")
        add_commands(parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser))
        args = parser.parse_args(arguments)
        args.handler(args)
    return run_cli("calibkit", main, argv)


def truth_corners(record):
    return np.array([[np.nan, np.nan] if p is None else p for p in record], dtype=float)


def ray_errors_deg(truth, fitted, fov_deg, steps=24):
    """Angle (deg) between true rays and the fitted model's rays of the same pixels after the best roll, per
    off-axis angle up to fov/2: (steps, azimuths)."""
    angles = np.radians(np.linspace(0, fov_deg / 2, steps))
    rays = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)]
                     for a in angles for b in np.linspace(-np.pi, np.pi, 16, endpoint=False)])
    uv, valid = truth.project(rays)
    assert valid.all()
    back, valid = fitted.unproject(uv)
    assert valid.all()

    def errors(roll):
        rolled = back @ Rotation.from_rotvec([0, 0, roll]).as_matrix().T
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(rolled, rays), axis=1), np.sum(rolled * rays, 1)))

    roll = minimize_scalar(lambda r: np.mean(errors(r) ** 2), bounds=(-0.05, 0.05), method="bounded").x
    return errors(roll).reshape(steps, -1)


@pytest.fixture(scope="module")
def single_set(tmp_path_factory):
    """12 renders through a 220° equidistant 400 x 400 lens with an off-centre principal point."""
    root = tmp_path_factory.mktemp("fit-single")
    truth = calibkit.OCam.equidistant(400, 400, 220.0, cx=201.3, cy=198.6, radius=195)
    truth.save(root / "truth.json")
    synth.write_board_set(root / "truth.json", root / "images", 12, PATTERN, SQUARE, seed=3)
    return root, truth, json.loads((root / "images" / "synthetic_ground_truth.json").read_text())


@pytest.fixture(scope="module")
def single_fit(single_set, tmp_path_factory):
    root, _, _ = single_set
    out = tmp_path_factory.mktemp("fit-single-out")
    code = calibkit_fit(["fit-ocam", str(root / "images"), "--pattern", "9x6", "--square", str(SQUARE),
                         "--fov", "220", "--out", str(out)])
    assert code == 0
    return out


def test_detected_corners_match_the_ground_truth(single_set):
    root, truth, gt = single_set
    approx = calibkit.OCam.equidistant(400, 400, 220.0)
    accepted = 0
    for record in gt["views"]:
        image = cv2.imread(str(root / "images" / record["file"]), cv2.IMREAD_GRAYSCALE)
        found = detect_corners(image, PATTERN, approx)
        expected = truth_corners(record["corners"])
        if found.corners is None:
            assert found.reason
            continue
        accepted += 1
        assert np.all(np.isfinite(expected)), f"{record['file']}: a board with hidden corners was accepted"
        error = np.linalg.norm(found.corners - expected, axis=1)  # same order: no 180° flip for a 9x6 board
        assert np.sqrt(np.mean(error ** 2)) < 0.15 and error.max() < 0.8, (record["file"], error.max())
        # The fallback alone (rectified patch mapped back, then refined) finds the same corners.
        rectified = detect_rectified(image, PATTERN, approx)
        if rectified is not None:
            rectified = canonical_order(image, _refine(image, rectified, PATTERN), PATTERN)
            assert np.max(np.linalg.norm(rectified - found.corners, axis=1)) < 0.1
    assert accepted >= 6


def test_fit_ocam_command_recovers_the_lens(single_set, single_fit):
    _, truth, _ = single_set
    written = calibkit.load_camera(single_fit / "calib_results.txt")
    fitted = calibkit.load_camera(single_fit / "camera.json")
    assert written.ss == pytest.approx(fitted.ss, rel=1e-15) and written.xc == fitted.xc
    centre_true, _ = truth.project(np.array([0.0, 0.0, 1.0]))
    centre_fit, _ = fitted.project(np.array([0.0, 0.0, 1.0]))
    assert np.linalg.norm(centre_fit - centre_true) < 0.12  # 0.03 px with refined, window-weighted corners
    # 8 small boards at 400 px; cornerSubPix's ~0.07 px corner bias alone gave up to 0.25°, refined corners 0.05°,
    # refined corners weighted by their window radius 0.025° (also over the full 220°).
    errors = ray_errors_deg(truth, fitted, 200.0)
    assert errors.max() < 0.1, errors.max(1)
    # invpol covers the whole nominal field of view and matches the exact projection there.
    edge = np.radians(np.linspace(0, 110, 50))
    rays = np.stack([np.sin(edge), np.zeros_like(edge), np.cos(edge)], 1)
    exact, _ = fitted.project(rays)
    fast = fitted.project_invpol(rays)[0]
    assert np.max(np.abs(exact - fast)) < 0.02
    report = (single_fit / "report.html").read_text()
    assert "converged" in report and "view_000.png" in report
    for name in ("camera_rms.png", "camera_residuals.png", "camera_coverage.png", "camera_corners.png",
                 "camera_rays.png"):
        assert (single_fit / name).stat().st_size > 1000


def test_mei_fit_is_comparable_with_omnidir_on_held_out_views():
    """KITTI-360 image_02 (MEI) as the truth, 0.2 px corner noise; 12 training and 6 held-out views."""
    truth = calibkit.load_camera(calibkit.rig.kitti360_calibration_dir() / "image_02.yaml")
    board = board_points(PATTERN, 0.06)
    rng = np.random.default_rng(5)
    table = calibkit.ray_table(truth, resize=(350, 350))
    views = []
    while len(views) < 18:
        pose = synth.random_board_pose(truth, table, PATTERN, 0.06, rng)
        uv, valid = truth.project(board @ pose[:3, :3].T + pose[:3, 3])
        inside = np.all((uv > 5) & (uv < np.array(truth.size) - 5), axis=1)
        if valid.all() and inside.all():
            views.append(uv + rng.normal(0, 0.2, uv.shape))
    views = np.array(views)
    train, held = views[:12], views[12:]
    ours = fit_mei(board, train, *truth.size)
    assert ours.converged and abs(ours.rms_px / (0.2 * np.sqrt(2)) - 1) < 0.1
    reference, _, used = omnidir_calibrate(board, train, *truth.size)
    ours_held = held_out_rms(ours.camera, board, held)
    # The start converted from an OCam fit finds the true basin (xi ~ 2.2, k2 ~ 1.6), which omnidir misses.
    assert abs(ours.camera.xi - truth.xi) < 0.1
    assert ours_held < 1.05 * held_out_rms(truth, board, held)  # the true lens on the same corners: the floor
    assert reference is not None and len(used) >= 10
    assert ours_held <= held_out_rms(reference, board, held)


def test_dual_split_and_pixel_maps_round_trip():
    rng = np.random.default_rng(0)
    front, rear = rng.integers(0, 255, (2, 40, 40), dtype=np.uint8)
    from converters.synth.dur360bev import pack_dual_fisheye

    halves = split_dual(pack_dual_fisheye(rear, front))
    np.testing.assert_array_equal(halves["front"], front)
    np.testing.assert_array_equal(halves["rear"], rear)
    pixels = rng.uniform(0, 39, (10, 2))
    for lens, side in (("front", "right"), ("rear", "left")):
        stored = stored_from_upright(pixels, 40, lens)
        np.testing.assert_allclose(stored, synth.dual_stored_pixels(pixels, 40, side))
        np.testing.assert_allclose(upright_from_stored(stored, 40, lens), pixels)


def test_rig_transform_from_boards_seen_by_both_lenses():
    lens = calibkit.OCam.equidistant(400, 400, 220.0)
    board = board_points(PATTERN, SQUARE)
    rng = np.random.default_rng(2)
    shared = []
    for _ in range(3):  # boards beside the rig, seen by both 220° lenses beyond 90°
        rotation = Rotation.from_rotvec([0, np.pi / 2, 0]) * Rotation.from_rotvec(rng.normal(0, 0.1, 3))
        points = board - board.mean(0)
        front_points = rotation.apply(points) + [0.3, rng.normal(0, 0.02), rng.normal(0, 0.02)]
        rear_points = front_points @ synth.DUAL_FRONT_FROM_REAR[:3, :3].T  # its own inverse
        shared.append((lens.project(front_points)[0] + rng.normal(0, 0.05, (len(board), 2)),
                       lens.project(rear_points)[0] + rng.normal(0, 0.05, (len(board), 2))))
    # Poses are solved for the board points in the board frame, which the pixels above observe centred.
    matrix, spread = rig_from_shared_views({"front": lens, "rear": lens}, board - board.mean(0), shared)
    angle = np.degrees(Rotation.from_matrix(matrix[:3, :3] @ synth.DUAL_FRONT_FROM_REAR[:3, :3].T).magnitude())
    assert angle < 0.05 and np.linalg.norm(matrix[:3, 3]) < 2e-3 and spread.max() < 0.1


def test_dual_fisheye_command_fits_both_lenses(tmp_path):
    lens = calibkit.OCam.equidistant(320, 320, 200.0)
    lens.save(tmp_path / "lens.json")
    synth.write_board_set(tmp_path / "lens.json", tmp_path / "images", 14, PATTERN, SQUARE, seed=11,
                          dual_fisheye=True)
    out = tmp_path / "out"
    results = run([tmp_path / "images"], PATTERN, SQUARE, dual=True, out=out, progress=False)
    gt = {r["file"]: r["corners"] for r in json.loads((tmp_path / "images" / "synthetic_ground_truth.json")
                                                      .read_text())["views"]}
    for result in results:  # corners mapped back to the stored frame match the simulator's
        for file, pixels in zip(result.files, result.pixels):
            expected = truth_corners(gt[file.name][result.name])
            assert np.max(np.linalg.norm(stored_from_upright(pixels, 320, result.name) - expected, axis=1)) < 0.8
    rig = json.loads((out / "rig.json").read_text())
    if rig["views_seen_by_both"]:
        # Each lens's frame is fixed only up to a roll (traded with the stretch d - e), which enters the rig.
        assert np.allclose(rig["front_from_rear"], synth.DUAL_FRONT_FROM_REAR, atol=0.015)
    else:
        assert rig["source"].startswith("nominal")
    for name in ("front", "rear"):
        fitted = calibkit.load_camera(out / f"calib_results_{name}.txt")
        assert calibkit.load_camera(out / f"camera_{name}.json").ss == pytest.approx(fitted.ss)
        centre, _ = fitted.project(np.array([0.0, 0.0, 1.0]))
        assert np.linalg.norm(centre - [159.5, 159.5]) < 0.2  # 0.04 / 0.06 px
        # Few views (7-9 per lens) of a 320 px lens (92 px/rad): 0.1 px at the centre is already 0.06°.
        assert ray_errors_deg(lens, fitted, 180.0).max() < 0.35  # 0.04° / 0.19°
    assert "front" in (out / "report.html").read_text() and "rear" in (out / "report.html").read_text()


def test_bad_input_is_one_line_and_exit_code_2(tmp_path, single_set, capsys):
    root, _, _ = single_set
    empty = tmp_path / "empty"
    empty.mkdir()
    assert calibkit_fit(["fit-ocam", str(empty), "--pattern", "9x6", "--square", "0.03", "--out",
                         str(tmp_path / "o")]) == 2
    assert "no images" in capsys.readouterr().err
    (tmp_path / "broken.png").write_bytes(b"not a png")
    assert calibkit_fit(["fit-ocam", str(tmp_path / "broken.png"), "--pattern", "9x6", "--square", "0.03",
                         "--out", str(tmp_path / "o")]) == 2
    assert "broken.png: not a readable image" in capsys.readouterr().err
    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((20, 30), np.uint8))
    assert calibkit_fit(["fit-ocam", str(root / "images" / "view_000.png"), str(tmp_path / "small.png"),
                         "--pattern", "9x6", "--square", "0.03", "--out", str(tmp_path / "o")]) == 2
    assert "small.png: image is 30x20, the others are 400x400" in capsys.readouterr().err
    two = sorted((root / "images").glob("view_00[12].png"))
    assert calibkit_fit(["fit-mei", *map(str, two), "--pattern", "9x6", "--square", "0.03", "--fov", "220",
                         "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err  # the progress bar precedes the one-line message
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == ("calibkit: error: camera: 2 usable board views found in 2 images, "
                                            f"at least 3 are needed (why each image was rejected: {tmp_path}/o/"
                                            "report.html)")
    assert calibkit_fit(["fit-ocam", str(empty), "--pattern", "6x6", "--square", "0.03", "--out", "x"]) == 2


def test_the_python_api_fits_what_the_command_writes(single_set, single_fit, tmp_path, capsys):
    root, _, _ = single_set
    (lens,) = calibkit.fit_ocam([root / "images"], pattern="9x6", square=SQUARE, fov_deg=220.0, out=tmp_path,
                                progress=False)
    written = calibkit.load_camera(single_fit / "camera.json")
    assert lens.camera.to_dict() == written.to_dict()
    assert calibkit.load_camera(tmp_path / "camera.json").to_dict() == written.to_dict()
    with pytest.raises(UserError, match="has no unique corner order") as raised:
        calibkit.fit_ocam([root / "images"], pattern=(9, 9), square=SQUARE, out=tmp_path / "x")
    assert calibkit_fit(["fit-ocam", str(root / "images"), "--pattern", "9x9", "--square", str(SQUARE),
                         "--out", str(tmp_path / "y")]) == 2
    assert "has no unique corner order" in capsys.readouterr().err and "square pattern" in str(raised.value)
