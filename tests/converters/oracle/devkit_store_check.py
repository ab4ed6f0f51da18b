"""Oracle: the stock nuscenes-devkit 1.2.0 loads a converted store and runs DetectionEval on it (.venv-oracle only).

Input: {"dataroot", "version", "split", "classes", "attributes", "config": detection config dict, "submission"}.
The class and attribute vocabularies are swapped in place in the devkit's constant lists, and GT categories map to
classes by name (the store's category names are the class names).
Output: {"tables": {name: rows}, "samples": [{"token", "channels", "lidar_points"}], "metrics": summary}.
"""
import json
import os
import sys
import tempfile

from nuscenes import NuScenes
from nuscenes.eval.common import loaders
from nuscenes.eval.detection import constants
from nuscenes.eval.detection.config import DetectionConfig
from nuscenes.eval.detection.evaluate import DetectionEval
from nuscenes.utils.data_classes import LidarPointCloud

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
classes = payload["classes"]
constants.DETECTION_NAMES[:] = classes
constants.ATTRIBUTE_NAMES[:] = payload["attributes"]
loaders.category_to_detection_name = lambda name: name if name in classes else None
with tempfile.TemporaryDirectory() as folder:
    path = os.path.join(folder, "results.json")
    with open(path, "w") as handle:
        json.dump(payload["submission"], handle)
    evaluator = DetectionEval(nusc, DetectionConfig.deserialize(payload["config"]), path, payload["split"],
                              os.path.join(folder, "eval"), verbose=False)
    metrics = evaluator.main(render_curves=False)
with open(sys.argv[2], "w") as handle:
    json.dump({"tables": tables, "samples": samples, "metrics": metrics}, handle)
