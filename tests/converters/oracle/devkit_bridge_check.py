"""Oracle: with ``eval.devkit_bridge`` the stock devkit renders a store's sample and reads a custom split's ground
truth (.venv-oracle only).

Input: {"dataroot", "version", "split", "out"}. Output: {"stock_render_error", "stock_load_gt_error",
"classes", "ground_truth": {class: boxes}, "rendered": [PNG paths]}.
"""
import json
import os
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository: eval.devkit_bridge only

import matplotlib

matplotlib.use("Agg")
from nuscenes import NuScenes
from nuscenes.eval.common.loaders import load_gt
from nuscenes.eval.detection.data_classes import DetectionBox

from eval.devkit_bridge import register_store, split_ground_truth

with open(sys.argv[1]) as handle:
    payload = json.load(handle)
nusc = NuScenes(version=payload["version"], dataroot=payload["dataroot"], verbose=False)
sample = nusc.sample[0]["token"]
answer = {}
try:
    nusc.render_sample(sample, out_path=os.path.join(payload["out"], "stock.png"), verbose=False)
    answer["stock_render_error"] = None
except KeyError as error:
    answer["stock_render_error"] = f"KeyError {error}"
try:
    load_gt(nusc, payload["split"], DetectionBox)
    answer["stock_load_gt_error"] = None
except ValueError as error:
    answer["stock_load_gt_error"] = str(error)
answer["classes"] = register_store(nusc)
boxes = split_ground_truth(nusc, payload["split"])
answer["ground_truth"] = dict(Counter(box.detection_name for box in boxes.all))
answer["rendered"] = [os.path.join(payload["out"], "sample.png"), os.path.join(payload["out"], "lidar.png")]
nusc.render_sample(sample, out_path=answer["rendered"][0], verbose=False)
nusc.render_sample_data(nusc.get("sample", sample)["data"]["LIDAR_TOP"], out_path=answer["rendered"][1],
                        verbose=False)
with open(sys.argv[2], "w") as handle:
    json.dump(answer, handle)
