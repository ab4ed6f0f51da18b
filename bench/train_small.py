"""The paper's comparisons on a CPU budget, with seeds: LiDAR-only, fusion and camera-only detectors trained the same
way on the same cropped KITTI-360 replica, with the camera stream's health measured in every run.

    python bench/train_small.py [--models CONFIG ...] [--seeds 3]
        [--steps 400] [--recipe camera|camera-aux|paper] [--jobs 2] [--data STORE] [--out bench-output/train_small]

Without ``--data`` it synthesises a KITTI-360 replica (160 frames at half scale, seed 0: one 80-frame scene for
training, one for validation) and converts it with the paper's crop (704x256 at full scale = 352x128 here) into
OUT/store, reused by later runs. Every model gets the same number of steps, ``2 x --steps``: fusion models are
trained BEVFusion's way, in two stages, ``--steps`` from the first-stage CenterPoint run of the same seed
(``--init-from``, trained ``--steps`` first); the reported CenterPoint continues that run for ``--steps`` more; the
camera-only models train ``2 x --steps`` from scratch. ``--recipe camera`` adds the camera-stream recipe of
``RECIPES`` (LiDAR depth supervision, the frustum's own z range) to every model with a camera; ``camera-aux`` also
adds the camera-only detection loss (LiDAR BEV zeroed) to the fusion models; ``paper`` trains as the paper's configs
do. Runs go ``--jobs`` at a time, one thread each; a finished run (``OUT/runs/NAME-seedK/result.json``) is read back instead of trained again, so an
interrupted benchmark resumes.

Per run: mAP, NDS, NDS_-v (``NDS_3``), per-sector NDS, the depth diagnostics (:mod:`fusion.diagnostics`) and, for
fusion models, the camera contribution (NDS of the full model minus NDS with the camera BEV zeroed). A run with a
camera counts only if its median depth error beats the best constant depth's. Per model: mean and 95 % t-interval
over the counted seeds. Writes OUT/runs.csv, OUT/summary.csv, OUT/summary.md and OUT/summary.png.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import csv
import math
import multiprocessing
import statistics
import sys
import time
from pathlib import Path

MODELS = ("centerpoint", "ga_hf_c", "bevfusion", "dap_bevdet", "bevdet")
# the camera-stream recipe (README "Training recipes"): config fields and TrainOptions fields
RECIPES = {
    "paper": {"config": {}, "options": {}},
    "camera": {"config": {"depth_loss_weight": 1.0, "frustum_z": (-10.0, 10.0)},
               "options": {}},
    "camera-aux": {"config": {"depth_loss_weight": 1.0, "frustum_z": (-10.0, 10.0), "camera_only_loss_weight": 1.0},
                   "options": {}},
}
REPORTED = ("mAP", "NDS", "NDS_3", "AP car", "NDS Right", "NDS Front", "NDS Left", "NDS Back", "camera/depth_error",
            "camera/depth_error_constant", "camera/depth_error_ratio", "camera/depth_entropy", "camera/outside_mass",
            "camera_contribution/NDS", "camera_contribution/mAP", "camera_contribution/NDS Left",
            "camera_contribution/NDS Right")


def replica_store(out: Path) -> Path:
    """OUT/store: a 160-frame half-scale KITTI-360 replica converted with the paper's crop (built once)."""
    import shutil

    from converters.cli import main as convertkit

    store = out / "store"
    if not (store / "v1.0-kitti360" / "splits.json").is_file():
        shutil.rmtree(store, ignore_errors=True)
        replica = out / "replica"
        shutil.rmtree(replica, ignore_errors=True)
        for argv in (["synth", "kitti360", str(replica), "--frames", "160", "--seed", "0", "--scale", "0.5", "--quiet"],
                     ["kitti360", str(replica), str(store), "--images", "crop", "352x128", "--quiet"]):
            if convertkit(argv):
                raise SystemExit(f"train_small: error: convertkit {' '.join(argv[:2])} failed")
        shutil.rmtree(replica)
    return store


STAGE_ONE = "centerpoint-stage1"


def run(name: str, seed: int, args) -> dict:
    """Train one model with one seed and evaluate it on the validation split (or read the finished run back)."""
    import dataclasses
    import json

    import torch

    from fusion.configs import TRAINING, build_config
    from fusion.data.dataset import Augmentation, StoreDataset
    from fusion.inference import validation_metrics
    from fusion.training.loop import TrainOptions, train

    out = Path(args.out) / "runs" / f"{name}-seed{seed}"
    if (out / "result.json").is_file():
        return json.loads((out / "result.json").read_text())
    torch.set_num_threads(1)
    recipe = RECIPES[args.recipe]
    config = build_config("centerpoint" if name == STAGE_ONE else name, args.dataset, args.size)
    if config.camera is not None and config.camera.grid != "rays" and recipe["config"]:  # CMT lifts no depth
        config = dataclasses.replace(config, camera=dataclasses.replace(config.camera, **recipe["config"]))
    preset = TRAINING[args.size]
    dataset = StoreDataset(args.data, args.train_split, config, augment=Augmentation())
    steps, init_from = 2 * args.steps, None
    if name == STAGE_ONE:
        steps = args.steps
    elif config.lidar is not None:
        steps, init_from = args.steps, str(Path(args.out) / "runs" / f"{STAGE_ONE}-seed{seed}" / "checkpoint.pt")
    options = TrainOptions(total_steps=steps, batch_size=args.batch_size, lr=preset["lr"],
                           warmup_steps=min(preset["warmup_steps"], steps // 5), checkpoint_every=steps,
                           seed=seed, precise_bn_batches=min(20, len(dataset) // args.batch_size), progress=False,
                           init_from=init_from, **(recipe["options"] if config.camera is not None else {}))
    started = time.process_time()
    result = train(config, dataset, out, options)
    cpu_minutes = (time.process_time() - started) / 60
    validation = StoreDataset(args.data, args.val_split, config)
    row = {"model": name, "seed": seed, "cpu_min": cpu_minutes,
           "s/step": statistics.median(r["seconds"] for r in result["history"][1:] or result["history"])}
    row.update(validation_metrics(result["model"], validation, args.data, args.val_split, args.dataset,
                                  args.batch_size, sectors=4))
    (out / "result.json").write_text(json.dumps(row))
    return row


def interval(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of its 95 % Student-t interval (nan half-width for fewer than two values)."""
    from scipy import stats

    values = [v for v in values if math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    mean = statistics.fmean(values)
    if len(values) < 2:
        return mean, math.nan
    return mean, stats.t.ppf(0.975, len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))


def counted(row: dict) -> bool:
    """A run with a camera counts only if its depth beats the best constant depth."""
    ratio = row.get("camera/depth_error_ratio")
    return ratio is None or (isinstance(ratio, float) and ratio < 1.0)


def summarise(rows: list[dict], models: list[str]) -> list[dict]:
    summary = []
    for name in models:
        runs = [row for row in rows if row["model"] == name]
        kept = [row for row in runs if counted(row)]
        entry = {"model": name, "runs": len(runs), "counted": len(kept)}
        for key in REPORTED:
            if any(key in row for row in runs):
                entry[key] = interval([row[key] for row in kept if key in row])
        summary.append(entry)
    return summary


def write_outputs(rows: list[dict], summary: list[dict], out: Path, args) -> None:
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with open(out / "runs.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    keys = [key for key in REPORTED if any(key in entry for entry in summary)]
    with open(out / "summary.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["model", "runs", "counted"] + [f"{k} {part}" for k in keys for part in ("mean", "ci95")])
        for entry in summary:
            writer.writerow([entry["model"], entry["runs"], entry["counted"]]
                            + [v for k in keys for v in entry.get(k, (math.nan, math.nan))])
    lines = [f"recipe `{args.recipe}`, {args.steps} steps x batch {args.batch_size}, seeds {args.seeds}; "
             "mean ± 95 % interval over the counted seeds", "",
             "| model | counted / runs | " + " | ".join(keys) + " |", "|---|---|" + "---|" * len(keys)]
    for entry in summary:
        cells = [_cell(*entry[k]) if k in entry else "" for k in keys]
        lines.append(f"| {entry['model']} | {entry['counted']} / {entry['runs']} | " + " | ".join(cells) + " |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    _plot(summary, out / "summary.png")


def _cell(mean: float, half: float) -> str:
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.3f}" if not math.isfinite(half) else f"{mean:.3f} ± {half:.3f}"


def orderings(summary: list[dict]) -> list[str]:
    """The paper's orderings as measured (mean NDS, with the intervals)."""
    by_name = {entry["model"]: entry for entry in summary}
    lines = []
    for better, worse, claim in (("ga_hf_c", "centerpoint", "fusion > LiDAR-only"),
                                 ("ga_hf_c", "bevfusion", "hybrid GA-HF > Cartesian BEVFusion"),
                                 ("dap_bevdet", "bevdet", "polar > Cartesian camera-only")):
        if better in by_name and worse in by_name and "NDS" in by_name[better] and "NDS" in by_name[worse]:
            (a, da), (b, db) = by_name[better]["NDS"], by_name[worse]["NDS"]
            holds = "holds" if a > b else "does not hold"
            lines.append(f"{claim}: NDS {_cell(a, da)} vs {_cell(b, db)} -> {holds} "
                         f"({'intervals overlap' if not (a - da > b + db or b - db > a + da) else 'intervals separate'})")
    return lines


def _plot(summary: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    metrics = [k for k in ("mAP", "NDS", "NDS_3", "NDS Right", "NDS Front", "NDS Left", "NDS Back")
               if any(k in entry for entry in summary)]
    figure, axis = plt.subplots(figsize=(10, 4))
    width = 0.8 / max(1, len(summary))
    for k, entry in enumerate(summary):
        means = [entry.get(m, (math.nan, math.nan))[0] for m in metrics]
        errors = [entry.get(m, (math.nan, math.nan))[1] for m in metrics]
        axis.bar([i + k * width for i in range(len(metrics))], means, width, yerr=[0 if not math.isfinite(e) else e
                                                                                  for e in errors],
                 capsize=2, label=f"{entry['model']} ({entry['counted']} seeds)")
    axis.set_xticks([i + 0.4 - width / 2 for i in range(len(metrics))], metrics)
    axis.set_ylabel("score (mean, 95 % interval)")
    axis.set_title("validation split of the cropped KITTI-360 replica")
    axis.legend(fontsize=8)
    figure.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(figure)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    from fusion.configs import VARIANTS

    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(VARIANTS), metavar="CONFIG",
                        help=f"named configs to train (any of {', '.join(VARIANTS)}; default: {' '.join(MODELS)})")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--batch-size", type=int, default=2)
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="camera")
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel, one thread each")
    parser.add_argument("--data", help="cropped nuScenes-format KITTI-360 store (default: synthesise one)")
    parser.add_argument("--dataset", default="kitti360")
    parser.add_argument("--train-split", default="kitti360_train")
    parser.add_argument("--val-split", default="kitti360_val")
    parser.add_argument("--size", default="small", choices=("tiny", "small", "full"))
    parser.add_argument("--out", default="bench-output/train_small")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.data is None:
        args.data = str(replica_store(out))
    if not Path(args.data).is_dir():
        print(f"train_small: error: {args.data}: store directory not found", file=sys.stderr)
        return 2
    models = list(args.models)
    first = [(STAGE_ONE, s) for s in range(args.seeds)]
    rest = [(n, s) for n in models for s in range(args.seeds)]
    rows = []
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
        for stage in (first, rest):
            futures = {pool.submit(run, n, s, args): (n, s) for n, s in stage}
            for future in concurrent.futures.as_completed(futures):
                row = future.result()
                if row["model"] != STAGE_ONE:
                    rows.append(row)
                print(f"{row['model']} seed {row['seed']}: NDS {row['NDS']:.4f} mAP {row['mAP']:.4f} "
                      f"({row['cpu_min']:.1f} CPU-min)", flush=True)
    rows.sort(key=lambda row: (models.index(row["model"]), row["seed"]))
    summary = summarise(rows, models)
    write_outputs(rows, summary, out, args)
    for line in orderings(summary):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
