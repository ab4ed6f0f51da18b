"""``convertkit infos --format mmdet3d``: LiDAR-frame boxes equal the simulator's ground truth."""
from __future__ import annotations

import io
import json
import pickle

import numpy as np

from converters.cli import main as convertkit

VERSION = "v1.0-fisheye3dod"


class PlainDataUnpickler(pickle.Unpickler):
    """Loads plain containers, numbers, strings and numpy values only: any other class or function reference is
    refused, which also shows the info files need no code of ours to load."""

    ALLOWED = {("numpy._core.multiarray", "scalar"), ("numpy._core.multiarray", "_reconstruct"),
               ("numpy", "dtype"), ("numpy", "ndarray")}

    def find_class(self, module, name):
        if (module, name) not in self.ALLOWED:
            raise pickle.UnpicklingError(f"the info file references {module}.{name}")
        return super().find_class(module, name)


def test_mmdet3d_infos_hold_the_ground_truth_boxes(fisheye3dod_replica, fisheye3dod_store, tmp_path):
    assert convertkit(["infos", str(fisheye3dod_store), "--format", "mmdet3d", "--out", str(tmp_path)]) == 0
    truth = json.loads((fisheye3dod_replica / "synthetic_ground_truth.json").read_text())
    frames = {f["frame_id"]: f for f in truth["frames"]}
    seen = 0
    for split in ("fisheye3dod_train", "fisheye3dod_val"):
        document = PlainDataUnpickler(io.BytesIO((tmp_path / f"{VERSION}_infos_{split}.pkl").read_bytes())).load()
        classes = document["metainfo"]["classes"]
        for info in document["data_list"]:
            assert (fisheye3dod_store / info["lidar_points"]["lidar_path"]).is_file()
            assert sorted(info["images"]) == ["CAM_BACK", "CAM_FRONT", "CAM_LEFT", "CAM_RIGHT"]
            frame = frames[info["lidar_points"]["lidar_path"].rsplit("__", 1)[1].split(".")[0]]
            assert len(info["instances"]) == len(frame["boxes"])
            for box in frame["boxes"]:
                x, y, z, length, width, height, yaw = box["bounding_box"]
                expected = [x, y, z - height / 2, length, width, height, yaw]
                match = [i for i in info["instances"] if np.abs(np.subtract(i["bbox_3d"], expected)).max() < 1e-6]
                assert len(match) == 1
                assert classes[match[0]["bbox_label_3d"]] == box["class"]
                assert match[0]["num_lidar_pts"] == box["num_lidar_pts"]
                seen += 1
    assert seen > 20
