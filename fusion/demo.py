"""The toolkit's main job on embedded synthetic data (``make demo``): simulate, calibrate, convert, train, rank.

Steps: the packaged KITTI-360 rig's field of view; synthetic KITTI-360, Dur360BEV and Fisheye3DOD replicas; a
dual-fisheye board set for a Dur360BEV-style 203° rig and ``calibkit fit-ocam`` on it (fit quality against the
known truth); conversion of every replica to a nuScenes store (KITTI-360 with the paper's crop) and its check;
brief training of a LiDAR-only, a fusion and a camera-only model on the KITTI-360 store with the camera-stream
recipe (GA-HF (C) starts from the CenterPoint run; camera models get LiDAR depth supervision and their own frustum
z range); inference; an ``evalkit leaderboard`` over the three submissions, GA-HF with its camera BEV zeroed (its
camera contribution) and a deliberately weak one; the attention map and a qualitative figure.  Everything goes under
``--out``; ``OUT/index.html`` links it all.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from calibkit.cli_support import ArgumentParser, UserError, run_cli

# CenterPoint first: GA-HF (C) starts from its checkpoint (BEVFusion's two-stage recipe)
MODELS = (("CenterPoint (LiDAR)", "centerpoint"), ("GA-HF (C)", "ga_hf_c"), ("DAP-BEVDet (camera)", "dap_bevdet"))
# the camera-stream recipe (README "Training recipes") for models with a camera
CAMERA_RECIPE = ["--depth-loss-weight", "1", "--frustum-z", "-10", "10"]
# steps per model: about three CPU-minutes each at the full size (GA-HF ~1 s/step, CenterPoint ~0.5 s/step); the
# KITTI-360 crop is the paper's 704x256 window at the replica's scale
SIZES = {"quick": dict(frames=6, other_frames=3, scale=0.25, views=8, size="tiny", board_poses=10, crop="176x64",
                       steps={"ga_hf_c": 30, "centerpoint": 30, "dap_bevdet": 10}),
         "full": dict(frames=40, other_frames=16, scale=0.5, views=16, size="small", board_poses=20, crop="352x128",
                      steps={"ga_hf_c": 150, "centerpoint": 300, "dap_bevdet": 120})}
WEAK = "GA-HF boxes moved/turned/shrunk (weak)"
NO_CAMERA = "GA-HF (C) with its camera BEV zeroed"


def _call(program, argv):
    """Run a toolkit CLI in-process; a non-zero exit stops the demo."""
    code = program(argv)
    if code:
        raise UserError(f"{' '.join(argv[:2])} exited with code {code}")


def _weak_submission(source: Path, target: Path) -> None:
    """A deliberately weak submission: the GA-HF boxes moved 3 m sideways, turned by 90° and shrunk to half size."""
    from pyquaternion import Quaternion

    quarter_turn = Quaternion(axis=[0.0, 0.0, 1.0], angle=np.pi / 2)
    submission = json.loads(source.read_text())
    for boxes in submission["results"].values():
        for box in boxes:
            box["translation"][1] += 3.0
            box["size"] = [0.5 * value for value in box["size"]]
            box["rotation"] = [float(v) for v in (quarter_turn * Quaternion(box["rotation"])).elements]
    target.write_text(json.dumps(submission))


def _first_sample(store: Path, split: str) -> str:
    """Token of the first sample of the first scene of ``split`` (splits.json lists scene names)."""
    from fusion.data.store import table_folder

    tables = table_folder(store)
    scene_name = json.loads((tables / "splits.json").read_text())[split][0]
    scenes = json.loads((tables / "scene.json").read_text())
    return next(scene["first_sample_token"] for scene in scenes if scene["name"] == scene_name)


def _main(argv=None) -> int:
    import calibkit as ck
    from calibkit.cli import main as calibkit
    from calibkit.demo import main as rig_demo
    from converters.cli import main as convertkit
    from eval.cli import main as evalkit
    from fusion.cli import main as fusionkit
    from fusion.demo_report import (board_extrinsics_quality, camera_contribution, dur360bev_fill_quality,
                                    leaderboard_rows, lens_fit_quality, write_index)

    parser = ArgumentParser(prog="python -m fusion.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="demo-output", help="output folder (default demo-output)")
    parser.add_argument("--size", choices=SIZES, default="full", help="quick: the smallest run (tests)")
    args = parser.parse_args(argv)
    settings = SIZES[args.size]
    out = Path(args.out)
    work = out / "work"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    boards, lens = work / "boards", ck.OCam.equidistant(640, 640, 203.0)
    lens_file = work / "lens_203.json"
    kitti360_camera = work / "kitti360" / "calibration" / "image_02.yaml"
    store = {name: work / f"store-{name}" for name in ("kitti360", "dur360bev", "fisheye3dod")}

    steps = [("field of view of the packaged KITTI-360 rig", lambda: _call(rig_demo, ["--out", str(out)]))]
    for name in store:
        frames = settings["frames" if name == "kitti360" else "other_frames"]
        scale = 1.0 if name == "dur360bev" else settings["scale"]  # native 1280x640, as the board set's rig
        steps.append((f"synthesise a {name} replica", lambda name=name, frames=frames, scale=scale: _call(
            convertkit, ["synth", name, str(work / name), "--frames", str(frames), "--seed", "0", "--scale",
                         str(scale), "--quiet"])))
    steps += [
        ("render a dual-fisheye board set (203° lenses)", lambda: (lens.save(lens_file), _call(calibkit, [
            "synth-board", str(lens_file), str(boards), "--views", str(settings["views"]), "--pattern", "9x6",
            "--square", "0.05", "--seed", "0", "--dual-fisheye"]))),
        ("calibkit fit-ocam --dual-fisheye", lambda: _call(calibkit, [
            "fit-ocam", str(boards), "--pattern", "9x6", "--square", "0.05", "--dual-fisheye",
            "--out", str(out / "calibration")])),
        ("render a LiDAR + camera board scene (KITTI-360 image_02 rig)", lambda: _call(calibkit, [
            "synth-lidar-board", str(work / "lidar-board"), "--camera", str(kitti360_camera), "--poses",
            str(settings["board_poses"]), "--seed", "0"])),
        ("calibkit fit-extrinsics --method board", lambda: _call(calibkit, [
            "fit-extrinsics", "--method", "board", "--camera", str(work / "lidar-board" / "camera.json"),
            "--lidar", str(work / "lidar-board" / "lidar"), "--images", str(work / "lidar-board" / "image"),
            "--pattern", "7x5", "--square", "0.1", "--out", str(out / "extrinsics")])),
        ("calibkit fill-dur360bev (board set + the replica's own frames)", lambda: _call(calibkit, [
            "fill-dur360bev", str(work / "dur360bev"), "--boards", str(boards), "--pattern", "9x6", "--square",
            "0.05", "--frames", str(settings["other_frames"]), "--out", str(out / "dur360bev_calibration.json")])),
    ]
    for name, path in store.items():
        extra = {"dur360bev": ["--calibration", str(out / "dur360bev_calibration.json")],
                 "kitti360": ["--images", "crop", settings["crop"]]}.get(name, [])
        steps.append((f"convert the {name} replica to a nuScenes store", lambda name=name, path=path, extra=extra:
                      _call(convertkit, [name, str(work / name), str(path), "--quiet", *extra])))
        steps.append((f"check the {name} store", lambda path=path: _call(convertkit, ["check", str(path)])))
    checkpoint = str(work / "run_ga_hf_c" / "checkpoint.pt")
    for title, config in MODELS:
        run = work / f"run_{config}"
        recipe = CAMERA_RECIPE if config != "centerpoint" else []
        if config == "ga_hf_c":
            recipe = recipe + ["--init-from", str(work / "run_centerpoint" / "checkpoint.pt")]
        steps.append((f"train {title}", lambda config=config, run=run, recipe=recipe: _call(fusionkit, [
            "train", "--config", config, "--dataset", "kitti360", "--size", settings["size"], "--data",
            str(store["kitti360"]), "--out", str(run), "--max-steps", str(settings["steps"][config]), "--split",
            "kitti360_train", "--workers", "0", *recipe])))
        steps.append((f"inference {title}", lambda run=run, config=config: _call(fusionkit, [
            "test", "--checkpoint", str(run / "checkpoint.pt"), "--data", str(store["kitti360"]), "--split",
            "kitti360_val", "--out", str(work / f"results_{config}.json"), "--workers", "0"])))
    steps.append(("inference GA-HF (C) with its camera BEV zeroed (camera contribution)", lambda: _call(fusionkit, [
        "test", "--checkpoint", checkpoint, "--data", str(store["kitti360"]), "--split", "kitti360_val",
        "--out", str(work / "results_ga_hf_c_no_camera.json"), "--workers", "0", "--ablate", "camera"])))
    names = ",".join([title for title, _ in MODELS] + [NO_CAMERA, WEAK])
    steps.append(("a deliberately weak submission", lambda: _weak_submission(
        work / "results_ga_hf_c.json", work / "results_weak.json")))
    steps.append(("evalkit leaderboard", lambda: _call(evalkit, [
        "leaderboard", "--gt", str(store["kitti360"]), "--split", "kitti360_val", "--preset", "kitti360",
        "--sectors", "4", *[str(work / f"results_{config}.json") for _, config in MODELS],
        str(work / "results_ga_hf_c_no_camera.json"), str(work / "results_weak.json"), "--names", names,
        "--out", str(out / "leaderboard")])))
    steps.append(("GA-HF attention map M_s", lambda: _call(fusionkit, [
        "attention", "--checkpoint", checkpoint, "--data", str(store["kitti360"]), "--split", "kitti360_val",
        "--samples", "4", "--out", str(out / "attention.png")])))
    steps.append(("qualitative figure", lambda: _call(fusionkit, [
        "show", "--checkpoint", checkpoint, "--data", str(store["kitti360"]), "--sample",
        _first_sample(store["kitti360"], "kitti360_val"), "--out", str(out / "qualitative.png")])))
    start = time.perf_counter()
    for index, (title, action) in enumerate(steps, start=1):
        print(f"\n[{index}/{len(steps)}] {title}", flush=True)
        began = time.perf_counter()
        try:
            action()
        except UserError as error:
            raise UserError(f"step {index} ({title}) failed: {error}") from None
        print(f"    ({time.perf_counter() - began:.0f} s)", flush=True)
    ranking = leaderboard_rows(out / "leaderboard" / "leaderboard.md")
    summary = {"lens fit vs truth": lens_fit_quality(out / "calibration", lens),
               "board extrinsics vs truth": board_extrinsics_quality(
                   out / "extrinsics" / "extrinsics.json", work / "lidar-board" / "synthetic_ground_truth.json"),
               "Dur360BEV fill-in extrinsics vs truth": dur360bev_fill_quality(
                   out / "dur360bev_calibration.json", work / "dur360bev" / "synthetic_ground_truth.json"),
               "leaderboard (best first)": ranking,
               "GA-HF camera contribution (NDS, full minus camera BEV zeroed)": camera_contribution(
                   out / "leaderboard" / "leaderboard.csv", "GA-HF (C)", NO_CAMERA),
               "weak submission": WEAK, "full model": "GA-HF (C)",
               "stores": {name: str(path) for name, path in store.items()},
               "seconds": round(time.perf_counter() - start, 1)}
    index = write_index(out, summary, [
        ("KITTI-360 rig field of view", "fov.png"), ("sector breakdown", "leaderboard/sectors.png"),
        ("GA-HF spatial attention M_s", "attention.png"), ("GA-HF predictions (qualitative)", "qualitative.png")],
        [("leaderboard", "leaderboard/leaderboard.html"), ("leaderboard by sector", "leaderboard/sectors.html"),
         ("dual-fisheye calibration", "calibration/report.html"),
         ("LiDAR-camera extrinsics (board method)", "extrinsics/report.html"),
         ("Dur360BEV calibration fill-in", "dur360bev_calibration.json")])
    for lens_name, figures in summary["lens fit vs truth"].items():
        print(f"{lens_name} lens: principal point {figures['principal_point_error_px']:.2f} px, largest ray error "
              f"{figures['max_ray_error_deg']:.3f} deg from the truth")
    for title in ("board extrinsics vs truth", "Dur360BEV fill-in extrinsics vs truth"):
        print(f"{title}: {json.dumps(summary[title])}")
    print("leaderboard: " + " > ".join(ranking))
    print(f"GA-HF camera contribution: NDS {summary['GA-HF camera contribution (NDS, full minus camera BEV zeroed)']:+.4f}")
    print(f"done in {summary['seconds']:.0f} s; open {index}")
    return 0


def main(argv=None) -> int:
    return run_cli("demo", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
