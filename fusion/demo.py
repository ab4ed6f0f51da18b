"""The toolkit's main job on embedded synthetic data (``make demo``): simulate, calibrate, convert, train, rank.

Steps: the packaged KITTI-360 rig's field of view; a synthetic KITTI-360 replica; a dual-fisheye board set for a
Dur360BEV-style 203° rig and ``calibkit fit-ocam`` on it (fit quality against the known truth); conversion to a
nuScenes store and its check; brief training of GA-HF (C), a LiDAR-only and a camera-only model; inference; an
``evalkit leaderboard`` over the three submissions plus a deliberately weak one.  Everything goes under ``--out``.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from calibkit.cli_support import ArgumentParser, UserError, run_cli

MODELS = (("GA-HF (C)", "ga_hf_c"), ("CenterPoint (LiDAR)", "centerpoint"), ("DAP-BEVDet (camera)", "dap_bevdet"))
SIZES = {"quick": dict(frames=6, scale=0.25, steps=3, views=8, size="tiny"),
         "full": dict(frames=24, scale=0.5, steps=60, views=16, size="small")}


def _call(program, argv):
    """Run a toolkit CLI in-process; a non-zero exit stops the demo."""
    code = program(argv)
    if code:
        raise UserError(f"{' '.join(argv[:2])} exited with code {code}")


def _weak_submission(source: Path, target: Path) -> None:
    """A deliberately weak submission: the GA-HF boxes moved 3 m sideways."""
    submission = json.loads(source.read_text())
    for boxes in submission["results"].values():
        for box in boxes:
            box["translation"][1] += 3.0
    target.write_text(json.dumps(submission))


def _fit_quality(folder: Path, truth_file: Path) -> str:
    import calibkit

    truth = calibkit.load_camera(truth_file)
    lines = []
    for lens in ("front", "rear"):
        fitted = calibkit.load_camera(folder / f"camera_{lens}.json")
        centre = np.hypot(fitted.xc - truth.xc, fitted.yc - truth.yc)
        lines.append(f"{lens} lens principal point {centre:.2f} px from the truth")
    return "; ".join(lines)


def _main(argv=None) -> int:
    from calibkit.cli import main as calibkit
    from calibkit.demo import main as rig_demo
    from converters.cli import main as convertkit
    from eval.cli import main as evalkit
    from fusion.cli import main as fusionkit

    parser = ArgumentParser(prog="python -m fusion.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="demo-output", help="output folder (default demo-output)")
    parser.add_argument("--size", choices=SIZES, default="full", help="quick: the smallest run (tests)")
    args = parser.parse_args(argv)
    settings = SIZES[args.size]
    out = Path(args.out)
    work = out / "work"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    replica, store, boards, lens = work / "kitti360", work / "store-kitti360", work / "boards", work / "lens_203.json"
    import calibkit as ck

    steps = [
        ("field of view of the packaged KITTI-360 rig", lambda: _call(rig_demo, ["--out", str(out)])),
        ("synthesise a KITTI-360 replica", lambda: _call(convertkit, [
            "synth", "kitti360", str(replica), "--frames", str(settings["frames"]), "--seed", "0",
            "--scale", str(settings["scale"]), "--quiet"])),
        ("render a dual-fisheye board set (203° lenses)", lambda: (ck.OCam.equidistant(640, 640, 203.0).save(lens),
                                                                   _call(calibkit, [
            "synth-board", str(lens), str(boards), "--views", str(settings["views"]), "--pattern", "9x6",
            "--square", "0.05", "--seed", "0", "--dual-fisheye"]))),
        ("calibkit fit-ocam --dual-fisheye", lambda: _call(calibkit, [
            "fit-ocam", str(boards), "--pattern", "9x6", "--square", "0.05", "--dual-fisheye",
            "--out", str(out / "calibration")])),
        ("convert the replica to a nuScenes store", lambda: _call(convertkit, [
            "kitti360", str(replica), str(store), "--quiet"])),
        ("check the store", lambda: _call(convertkit, ["check", str(store)])),
    ]
    for title, config in MODELS:
        run = work / f"run_{config}"
        steps.append((f"train {title}", lambda config=config, run=run: _call(fusionkit, [
            "train", "--config", config, "--dataset", "kitti360", "--size", settings["size"], "--data", str(store),
            "--out", str(run), "--max-steps", str(settings["steps"]), "--split", "kitti360_train",
            "--workers", "0"])))
        steps.append((f"inference {title}", lambda run=run, config=config: _call(fusionkit, [
            "test", "--checkpoint", str(run / "checkpoint.pt"), "--data", str(store), "--split", "kitti360_val",
            "--out", str(work / f"results_{config}.json"), "--workers", "0"])))
    names = ",".join([title for title, _ in MODELS] + ["GA-HF boxes moved 3 m (weak)"])
    steps.append(("a deliberately weak submission", lambda: _weak_submission(
        work / "results_ga_hf_c.json", work / "results_weak.json")))
    steps.append(("evalkit leaderboard", lambda: _call(evalkit, [
        "leaderboard", "--gt", str(store), "--split", "kitti360_val", "--preset", "kitti360", "--sectors", "4",
        *[str(work / f"results_{config}.json") for _, config in MODELS], str(work / "results_weak.json"),
        "--names", names, "--out", str(out / "leaderboard")])))
    start = time.perf_counter()
    for index, (title, action) in enumerate(steps, start=1):
        print(f"\n[{index}/{len(steps)}] {title}", flush=True)
        try:
            action()
        except UserError as error:
            raise UserError(f"step {index} ({title}) failed: {error}") from None
    print(f"\ncalibration: {_fit_quality(out / 'calibration', lens)}")
    print(f"done in {time.perf_counter() - start:.0f} s; open {out / 'leaderboard' / 'leaderboard.html'} "
          f"and {out / 'calibration' / 'report.html'}")
    return 0


def main(argv=None) -> int:
    return run_cli("demo", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
