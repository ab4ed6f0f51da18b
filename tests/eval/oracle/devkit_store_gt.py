"""Oracle: the devkit's own GT loading from a nuScenes store on a custom split (runs in .venv-oracle only).

Input: {"dataroot", "version", "split"}.
Output: {"sample_tokens", "gt": EvalBoxes.serialize(), "ego": {token: [x, y, z]}}.
"""
import json
import sys

from nuscenes import NuScenes
from nuscenes.eval.common.loaders import add_center_dist, get_samples_of_custom_split, load_gt_of_sample_tokens
from nuscenes.eval.detection.data_classes import DetectionBox

with open(sys.argv[1]) as handle:
    payload = json.load(handle)
nusc = NuScenes(version=payload["version"], dataroot=payload["dataroot"], verbose=False)
tokens = get_samples_of_custom_split(payload["split"], nusc)
gt = add_center_dist(nusc, load_gt_of_sample_tokens(nusc, tokens, DetectionBox))
ego = {}
for token in tokens:
    sd = nusc.get("sample_data", nusc.get("sample", token)["data"]["LIDAR_TOP"])
    ego[token] = nusc.get("ego_pose", sd["ego_pose_token"])["translation"]
boxes = {token: [dict(b, velocity=[float(v) for v in b["velocity"]]) for b in rows]
         for token, rows in gt.serialize().items()}
with open(sys.argv[2], "w") as handle:
    json.dump({"sample_tokens": tokens, "gt": boxes, "ego": ego}, handle)
