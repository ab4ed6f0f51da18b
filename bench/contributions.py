"""Stream contributions per angular sector of finished training runs (``bench/train_small.py`` run folders).

    python bench/contributions.py --data STORE --split kitti360_val RUN [RUN ...] [--out contributions.csv]

For each run's ``checkpoint.pt``: NDS overall and per sector (``--sectors 4``: front, left, back, right) of the full
model, and its camera contribution (NDS minus NDS with the camera BEV zeroed) overall and per sector, from one
prediction pass per run (:func:`fusion.inference.validation_metrics`). The KITTI-360 fisheyes look left and right, so
a camera that helps should help there. Prints a table with the mean and 95 % t-interval over the runs given.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

SECTORS = ("Front", "Left", "Back", "Right")


def main() -> int:
    import torch

    from fusion.api import load_trained_model, store_dataset
    from fusion.inference import validation_metrics
    from train_small import interval

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="kitti360_val")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    keys = ["NDS", *(f"NDS {s}" for s in SECTORS), "camera_contribution/NDS",
            *(f"camera_contribution/NDS {s}" for s in SECTORS)]
    rows = []
    for run in args.runs:
        model, config = load_trained_model(run / "checkpoint.pt")
        row = validation_metrics(model, store_dataset(args.data, args.split, config), args.data, args.split,
                                 config.dataset, sectors=4)
        rows.append({"run": str(run), **{k: row.get(k, float("nan")) for k in keys}})
        print(f"{run}: " + "  ".join(f"{k} {rows[-1][k]:+.4f}" for k in keys), flush=True)
    if args.out:
        with open(args.out, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=["run", *keys])
            writer.writeheader()
            writer.writerows(rows)
    print("| quantity | mean ± 95 % interval |\n|---|---|")
    for key in keys:
        mean, half = interval([row[key] for row in rows])
        print(f"| {key} | {mean:+.4f} ± {half:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
