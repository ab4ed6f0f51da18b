"""Oracle: the stock nuscenes-devkit 1.2.0 loads a converted store and runs DetectionEval on it (.venv-oracle only).

Input: {"dataroot", "version", "split", "classes", "attributes", "config": detection config dict, "submission"}.
The store's classes and attributes are registered with the devkit by the project's documented helper
(``eval.devkit_bridge.register_store``), as a user would.
Output: {"tables": {name: rows}, "samples": [{"token", "channels", "lidar_points"}], "metrics": summary}.
"""
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository: eval.devkit_bridge only

from nuscenes import NuScenes
from nuscenes.eval.detection.config import DetectionConfig
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.utils.data_classes import LidarPointCloud

from eval.devkit_bridge import register_store

with open(sys.argv[1]) as handle:
    payload = json.load(handle)
nusc = NuScenes(version=payload["version"], dataroot=payload["dataroot"], verbose=False)
tables = {name: len(getattr(nusc, name)) for name in nusc.table_names}
samples = []
for sample in nusc.sample:
    lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    cloud = LidarPointCloud.from_file(os.path.join(nusc.dataroot, lidar["filename"]))
    samples.append({"token": sample["token"], "channels": sorted(sample["data"]),
                    "lidar_points": int(cloud.points.shape[1])})
register_store(nusc, payload["classes"])
with tempfile.TemporaryDirectory() as folder:
    path = os.path.join(folder, "results.json")
    with open(path, "w") as handle:
        json.dump(payload["submission"], handle)
    evaluator = DetectionEval(nusc, DetectionConfig.deserialize(payload["config"]), path, payload["split"],
                              os.path.join(folder, "eval"), verbose=False)
    metrics = evaluator.main(render_curves=False)
with open(sys.argv[2], "w") as handle:
    json.dump({"tables": tables, "samples": samples, "metrics": metrics}, handle)
