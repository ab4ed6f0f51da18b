"""Oracle: the stock devkit's multi-sweep loader on a store with LiDAR sweeps (.venv-oracle only).

Input: {"dataroot", "version", "sample", "nsweeps"}. Output: {"points": [[x, y, z, time lag], ...]} as
``LidarPointCloud.from_file_multisweep`` returns them in the sample's LIDAR_TOP frame.
"""
import json
import sys

from nuscenes import NuScenes
from nuscenes.utils.data_classes import LidarPointCloud

with open(sys.argv[1]) as handle:
    payload = json.load(handle)
nusc = NuScenes(version=payload["version"], dataroot=payload["dataroot"], verbose=False)
cloud, times = LidarPointCloud.from_file_multisweep(nusc, nusc.get("sample", payload["sample"]), "LIDAR_TOP",
                                                    "LIDAR_TOP", nsweeps=payload["nsweeps"])
points = [[float(x), float(y), float(z), float(t)] for (x, y, z), t in zip(cloud.points[:3].T, times[0])]
with open(sys.argv[2], "w") as handle:
    json.dump({"points": points}, handle)
