"""Store reader and dataset against the generator's ego-frame truth; augmentation consistency; submission round trip."""
import math

import numpy as np
import pytest
import torch

from fusion.configs import build_config
from fusion.data.dataset import Augmentation, StoreDataset, band_crop
from fusion.data.poses import boxes_to_global
from fusion.data.store import StoreError, StoreIndex
from fusion.inference import evaluate_submission
from fusion_store import write_store


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    return root, write_store(root)


def inside(points, box):
    c, s = math.cos(box[6]), math.sin(box[6])
    d = points[:, :2] - box[:2]
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], points[:, 2] - box[2]], 1)
    return (np.abs(local) <= box[3:6] / 2 + 1e-4).all(1)


def test_split_order_and_errors(store):
    root, _ = store
    index = StoreIndex(root)
    assert index.split("toy_a") == ["toy_a-0", "toy_a-1", "toy_a-2"]
    assert len(index.split("toy_all")) == 5
    with pytest.raises(StoreError, match="predefined"):
        index.split("val")
    with pytest.raises(StoreError, match="'nope'"):
        index.split("nope")


def test_frames_come_back_in_the_ego_frame(store):
    root, reference = store
    dataset = StoreDataset(root, "toy_all", build_config("ga_hf_c", "kitti360", "tiny"))
    for i, token in enumerate(dataset.tokens):
        sample = dataset.load(i, seed=0)
        truth = reference[token]
        np.testing.assert_allclose(sample.points[:, :3].numpy(), truth["points"], atol=1e-4)
        # velocities come from the prev/next annotations (one-sided at chain ends), exact at constant speed
        np.testing.assert_allclose(sample.boxes.numpy(), truth["boxes"], atol=1e-4)
        assert sample.labels.tolist() == [0, 0]
        assert sample.images.shape == (2, 3, 64, 176) and sample.rays.shape == (2, 4, 11, 3)
        assert 0 <= sample.images.min() and sample.images.max() <= 1


def test_band_crop_keeps_the_input_aspect():
    assert band_crop(1400, 1400, (704, 256), 0.5) == (0, 446, 1400, 509)
    assert band_crop(640, 320, (640, 320), 0.5) == (0, 0, 640, 320)


def test_augmentation_moves_points_boxes_and_cameras_together(store):
    root, _ = store
    config = build_config("ga_hf_c", "kitti360", "tiny")
    plain = StoreDataset(root, "toy_all", config).load(1, seed=5)
    bev_only = Augmentation(image_zoom=(1.0, 1.0), image_shift=0.0, image_flip=False)
    augmented = StoreDataset(root, "toy_all", config, augment=bev_only).load(1, seed=5)
    p0, p1 = plain.points[:, :3].double().numpy(), augmented.points[:, :3].double().numpy()
    # the similarity A fitted from the points
    design = np.column_stack([p0, np.ones(len(p0))])
    solution, *_ = np.linalg.lstsq(design, p1, rcond=None)
    transform = np.eye(4)
    transform[:3, :] = solution.T
    assert not np.allclose(transform, np.eye(4), atol=1e-3)
    for box0, box1 in zip(plain.boxes.double().numpy(), augmented.boxes.double().numpy()):
        assert inside(p0, box0).sum() == inside(p1, box1).sum() > 100
    for before, after in zip(plain.cam_to_ego.double().numpy(), augmented.cam_to_ego.double().numpy()):
        np.testing.assert_allclose(after, transform @ before, atol=1e-4)
    torch.testing.assert_close(plain.rays, augmented.rays)  # same crop, same rays: the LUT stays valid


def test_ground_truth_as_submission_scores_car_ap_one(store):
    root, _ = store
    dataset = StoreDataset(root, "toy_all", build_config("centerpoint", "kitti360", "tiny"))
    results = {}
    for i, token in enumerate(dataset.tokens):
        sample = dataset.load(i, seed=0)
        frame = dataset.index.frame(token)
        boxes = boxes_to_global(sample.boxes.double().numpy(), frame.ego_to_global)
        results[token] = [{"sample_token": token, **b, "detection_name": "car", "detection_score": 0.9,
                           "attribute_name": ""} for b in boxes]
    submission = {"meta": {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False,
                           "use_external": False}, "results": results}
    result = evaluate_submission(submission, root, "toy_all", "kitti360")
    assert result.mean_dist_aps["car"] == pytest.approx(1.0)
    errors = result.label_tp_errors["car"]
    assert errors["trans_err"] < 1e-6 and errors["scale_err"] < 1e-6 and errors["orient_err"] < 1e-6
    assert errors["vel_err"] < 1e-6
