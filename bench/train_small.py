"""GA-HF vs CenterPoint (LiDAR) vs DAP-BEVDet (polar camera) vs BEVDet (Cartesian pinhole camera), trained the same
way on the same store, evaluated with the eval package: mAP, NDS, NDS_-v and per-sector NDS (Right/Front/Left/Back).

The paper's orderings are printed as ratios measured in this run: fusion / LiDAR-only (GA-HF over CenterPoint) and
polar / Cartesian (DAP-BEVDet over BEVDet). Whatever they come out as is what is reported.

    python bench/train_small.py [--data STORE] [--train-split kitti360_train] [--val-split kitti360_val]
        [--size small] [--steps 200] [--batch-size 2] [--out bench-output/train_small]

Without ``--data`` it synthesises the demo's KITTI-360 replica (40 frames at half scale, seed 0: one 20-frame scene
for training, one for validation) and converts it to OUT/store, reused by later runs. The size's training recipe
(``fusion.configs.TRAINING``) sets the learning rate, warm-up and image rotation. Single-thread step times on the
small size are about 1.0 s (GA-HF) and 0.55 s (CenterPoint), so the default 200 steps of the four models take
roughly 10 minutes on 2 free cores.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import statistics
import sys
from pathlib import Path

import torch

MODELS = ("ga_hf_c", "centerpoint", "dap_bevdet", "bevdet")


def free_cores() -> int:
    cores = len(os.sched_getaffinity(0))
    return max(1, min(cores, cores - int(os.getloadavg()[0] + 0.5)))


def replica_store(out: Path) -> Path:
    """OUT/store: the demo's KITTI-360 replica converted to a store (built once, then reused)."""
    import shutil

    from converters.cli import main as convertkit

    store = out / "store"
    if not (store / "v1.0-kitti360" / "splits.json").is_file():
        shutil.rmtree(store, ignore_errors=True)
        replica = out / "replica"
        for argv in (["synth", "kitti360", str(replica), "--frames", "40", "--seed", "0", "--scale", "0.5", "--quiet"],
                     ["kitti360", str(replica), str(store), "--quiet"]):
            if convertkit(argv):
                raise SystemExit(f"train_small: error: convertkit {' '.join(argv[:2])} failed")
        shutil.rmtree(replica)
    return store


def run(name: str, args) -> dict:
    from fusion.configs import TRAINING, build_config
    from fusion.data.dataset import Augmentation, StoreDataset
    from fusion.inference import evaluate_submission, predict_submission
    from fusion.training.loop import TrainOptions, train

    config = build_config(name, args.dataset, args.size)
    recipe = TRAINING[args.size]
    rotation = recipe["image_rotation"] if args.image_rotation is None else math.radians(args.image_rotation)
    dataset = StoreDataset(args.data, args.train_split, config, augment=Augmentation(image_rotation=rotation))
    options = TrainOptions(total_steps=args.steps, batch_size=args.batch_size,
                           lr=recipe["lr"] if args.lr is None else args.lr,
                           warmup_steps=min(recipe["warmup_steps"], args.steps // 5), checkpoint_every=args.steps,
                           seed=args.seed,
                           precise_bn_batches=min(20, len(dataset) // args.batch_size))
    result = train(config, dataset, Path(args.out) / name, options)
    validation = StoreDataset(args.data, args.val_split, config)
    submission = predict_submission(result["model"], validation, args.batch_size)
    evaluation = evaluate_submission(submission, args.data, args.val_split, args.dataset, sectors=4)
    seconds = statistics.median(row["seconds"] for row in result["history"][1:] or result["history"])
    row = {"model": name, "mAP": evaluation.mean_ap, "NDS": evaluation.nd_score, "s/step": seconds}
    row.update(evaluation.nds_variants)
    for sector, subset in evaluation.sectors.items():
        row[f"NDS {sector}"] = subset.nd_score
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", help="nuScenes-format KITTI-360 replica store (default: synthesise one)")
    parser.add_argument("--dataset", default="kitti360")
    parser.add_argument("--train-split", default="kitti360_train")
    parser.add_argument("--val-split", default="kitti360_val")
    parser.add_argument("--size", default="small", choices=("tiny", "small", "full"))
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch-size", type=int, default=2)
    parser.add_argument("--lr", type=float, help="peak learning rate (default: the size's recipe)")
    parser.add_argument("--image-rotation", type=float, help="largest image turn in degrees (default: the size's "
                                                             "recipe)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="bench-output/train_small")
    args = parser.parse_args()
    if args.data is None:
        args.data = replica_store(Path(args.out))
    if not Path(args.data).is_dir():
        print(f"train_small: error: {args.data}: store directory not found", file=sys.stderr)
        return 2
    torch.set_num_threads(free_cores())
    rows = [run(name, args) for name in MODELS]
    columns = list(dict.fromkeys(key for row in rows for key in row))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    with open(Path(args.out) / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    print("  ".join(f"{c:>12}" for c in columns))
    for row in rows:
        print("  ".join(f"{row[c]:>12.4f}" if isinstance(row[c], float) else f"{row[c]:>12}" for c in columns))
    by_name = {row["model"]: row for row in rows}

    def ratio(a, b, key="NDS"):
        return by_name[a][key] / by_name[b][key] if by_name[b][key] > 0 else math.nan

    print(f"fusion / LiDAR-only NDS (GA-HF / CenterPoint): {ratio('ga_hf_c', 'centerpoint'):.3f}")
    print(f"polar / Cartesian NDS (DAP-BEVDet / BEVDet): {ratio('dap_bevdet', 'bevdet'):.3f}")
    _plot(rows, Path(args.out) / "results.png")
    return 0


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    metrics = ["mAP", "NDS"] + [k for k in rows[0] if k.startswith("NDS ")]
    figure, axis = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(rows)
    for k, row in enumerate(rows):
        axis.bar([i + k * width for i in range(len(metrics))], [row[m] for m in metrics], width, label=row["model"])
    axis.set_xticks([i + 0.4 - width / 2 for i in range(len(metrics))], metrics)
    axis.set_ylabel("score")
    axis.legend()
    figure.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(figure)


if __name__ == "__main__":
    sys.exit(main())
