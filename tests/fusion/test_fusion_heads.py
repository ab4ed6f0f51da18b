"""CenterPoint / TransFusion head pieces against closed forms and reference loops."""
import itertools
import math

import numpy as np
import pytest
import torch

from fusion.geometry.grids import CartesianGrid
from fusion.models.heads import box_coding
from fusion.models.heads.center_head import CenterHead
from fusion.models.heads.losses import gaussian_focal_loss, sigmoid_focal_loss
from fusion.models.heads.targets import center_targets
from fusion.models.heads.transfusion_head import TransFusionHead, hungarian_match
from fusion.ops.gaussian import draw_gaussian, gaussian_radius
from fusion.ops.nms import circle_nms

GRID = CartesianGrid(-8.0, 8.0, -8.0, 8.0, 0.5, 0.5, -3.0, 3.0)


def reference_circle_nms(centres, scores, threshold):
    """The greedy loop of CenterPoint's numba ``circle_nms``, in plain Python."""
    order = sorted(range(len(scores)), key=lambda i: -scores[i])
    suppressed = [False] * len(scores)
    keep = []
    for a, i in enumerate(order):
        if suppressed[i]:
            continue
        keep.append(i)
        for j in order[a + 1:]:
            if (centres[i][0] - centres[j][0]) ** 2 + (centres[i][1] - centres[j][1]) ** 2 <= threshold:
                suppressed[j] = True
    return keep


@pytest.mark.parametrize("seed", range(5))
def test_circle_nms_matches_reference_loop(seed):
    g = torch.Generator().manual_seed(seed)
    centres = torch.rand(80, 2, generator=g) * 10
    scores = torch.rand(80, generator=g)
    kept = circle_nms(centres, scores, threshold=1.5)
    assert kept.tolist() == reference_circle_nms(centres.tolist(), scores.tolist(), 1.5)
    assert 1 < len(kept) < 80
    assert circle_nms(centres, scores, 1.5, max_keep=3).tolist() == kept[:3].tolist()


def test_gaussian_radius_closed_form():
    # the smallest of the three CornerNet roots, each (b + sqrt(b^2 - 4ac)) / 2
    h, w, o = 8.0, 4.0, 0.1
    roots = []
    for a, b, c in ((1, h + w, w * h * (1 - o) / (1 + o)), (4, 2 * (h + w), (1 - o) * w * h),
                    (4 * o, -2 * o * (h + w), (o - 1) * w * h)):
        roots.append((b + math.sqrt(b * b - 4 * a * c)) / 2)
    assert gaussian_radius(h, w, o) == pytest.approx(min(roots))


def test_draw_gaussian_matches_loop_and_clips_at_border():
    heatmap = torch.zeros(6, 7)
    heatmap[0, 0] = 0.9
    draw_gaussian(heatmap, (1, 0), 2)  # centre (col 1, row 0), truncated at the top/left
    sigma = 5 / 6
    for row in range(6):
        for col in range(7):
            inside = abs(col - 1) <= 2 and abs(row) <= 2
            value = math.exp(-((col - 1) ** 2 + row ** 2) / (2 * sigma**2)) if inside else 0.0
            expected = max(value, 0.9) if (row, col) == (0, 0) else value
            assert heatmap[row, col].item() == pytest.approx(expected, abs=1e-6)
    assert heatmap[0, 1] == 1.0


def test_gaussian_focal_loss_closed_form():
    logits = torch.tensor([2.0, -1.0, 0.5, -3.0])
    target = torch.tensor([1.0, 0.5, 0.0, 1.0])
    p = torch.sigmoid(logits)
    expected = -(torch.log(p[0]) * (1 - p[0]) ** 2 + torch.log(p[3]) * (1 - p[3]) ** 2
                 + torch.log(1 - p[1]) * p[1] ** 2 * 0.5**4 + torch.log(1 - p[2]) * p[2] ** 2) / 2
    torch.testing.assert_close(gaussian_focal_loss(logits, target), expected)


def test_sigmoid_focal_loss_closed_form():
    logits, target = torch.tensor([1.5, -0.5]), torch.tensor([1.0, 0.0])
    p = torch.sigmoid(logits)
    expected = -0.25 * (1 - p[0]) ** 2 * torch.log(p[0]) - 0.75 * p[1] ** 2 * torch.log(1 - p[1])
    torch.testing.assert_close(sigmoid_focal_loss(logits, target), expected)


def some_boxes():
    boxes = torch.tensor([[1.3, -2.2, 0.4, 4.0, 1.8, 1.5, 0.3, 1.0, -0.5],
                          [-5.1, 4.7, -0.2, 0.8, 0.6, 1.7, -2.9, 0.0, 0.2],
                          [6.2, 6.9, 0.1, 10.0, 2.5, 3.0, 1.6, 3.0, 0.0]])
    return boxes, torch.tensor([0, 2, 1])


def test_box_code_round_trip():
    boxes, _ = some_boxes()
    cells = torch.floor(box_coding.continuous_cell(boxes, GRID))
    decoded = box_coding.decode(box_coding.encode(boxes, cells, GRID), cells, GRID)
    torch.testing.assert_close(decoded, boxes)


def test_center_targets_peak_at_the_box_cell():
    boxes, labels = some_boxes()
    heatmap, index, mask, codes = center_targets(boxes, labels, [0, 1], GRID)
    assert mask.sum() == 2 and heatmap.shape == (2, 32, 32)
    for slot, (box, label) in enumerate([(boxes[0], 0), (boxes[2], 1)]):
        col, row = int((box[0] + 8) / 0.5), int((box[1] + 8) / 0.5)
        assert index[slot] == row * 32 + col and heatmap[label, row, col] == 1.0
        assert (heatmap[label] == 1.0).sum() == 1


def perfect_center_outputs(head, boxes, labels):
    """Head outputs that encode the ground truth exactly: logits +-10 at peaks, codes at the peak cells."""
    outputs = []
    for task in range(len(head.task_labels)):
        heatmap, index, mask, codes = head.targets(boxes, labels, task)
        logits = torch.where(heatmap == 1, torch.tensor(10.0), torch.tensor(-10.0))[None]
        dense_codes = torch.zeros(1, box_coding.CODE_DIM, GRID.ny * GRID.nx)
        for i in range(int(mask.sum())):
            dense_codes[0, :, index[i]] = codes[i]
        outputs.append({"heatmap": logits, "codes": dense_codes.view(1, -1, GRID.ny, GRID.nx)})
    return outputs


def test_center_head_decodes_perfect_outputs_to_the_ground_truth():
    boxes, labels = some_boxes()
    head = CenterHead(8, ("car", "truck", "pedestrian"), (("car", "truck"), ("pedestrian",)), GRID,
                      nms_radius=(4.0, 0.175))
    result = head.decode(perfect_center_outputs(head, boxes, labels))[0]
    assert len(result["scores"]) == 3
    order = torch.argsort(result["labels"])
    torch.testing.assert_close(result["boxes"][order], boxes[torch.argsort(labels)], atol=1e-5, rtol=0)
    losses = head.loss(perfect_center_outputs(head, boxes, labels), [boxes], [labels])
    assert losses["box"] < 1e-6 and losses["heatmap"] < 0.01


def test_center_head_forward_shapes():
    head = CenterHead(8, ("car", "truck"), (("car",), ("truck",)), GRID, with_velocity=False)
    outputs = head(torch.randn(2, 8, 32, 32))
    assert [o["heatmap"].shape for o in outputs] == [(2, 1, 32, 32)] * 2
    assert outputs[0]["codes"].shape == (2, 10, 32, 32) and (outputs[0]["codes"][:, 8:] == 0).all()


@pytest.mark.parametrize("seed", range(4))
def test_hungarian_match_is_the_brute_force_optimum(seed):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(6, 3, generator=g)
    centres = torch.rand(6, 2, generator=g) * 10
    gt_labels = torch.randint(0, 3, (4,), generator=g)
    gt_centres = torch.rand(4, 2, generator=g) * 10
    rows, cols, cost = hungarian_match(logits, centres, gt_labels, gt_centres, (10.0, 10.0))
    assert len(set(rows.tolist())) == 4 and sorted(cols.tolist()) == [0, 1, 2, 3]
    best = min(sum(cost[q, m] for m, q in enumerate(perm)) for perm in itertools.permutations(range(6), 4))
    assert cost[rows, cols].sum().item() == pytest.approx(float(best), rel=1e-6)


def test_hungarian_match_prefers_global_over_greedy():
    # greedy would give query 0 to GT 0 (distance 0.1) and leave query 1 far from GT 1
    centres = torch.tensor([[0.0, 0.0], [5.0, 0.0]])
    gt = torch.tensor([[0.1, 0.0], [-0.5, 0.0]])
    rows, cols, _ = hungarian_match(torch.zeros(2, 1), centres, torch.zeros(2, dtype=torch.long), gt, (1.0, 1.0))
    pairs = dict(zip(rows.tolist(), cols.tolist()))
    assert pairs == {0: 1, 1: 0}


def test_transfusion_head_loss_and_decode():
    torch.manual_seed(0)
    boxes, labels = some_boxes()
    head = TransFusionHead(8, ("car", "truck", "pedestrian"), GRID, num_proposals=20, hidden=16, heads=2, ffn=32)
    output = head(torch.randn(2, 8, 32, 32))
    assert output["class_logits"].shape == (2, 20, 3) and output["codes"].shape == (2, 20, 10)
    losses = head.loss(output, [boxes, boxes[:0]], [labels, labels[:0]])
    assert set(losses) == {"class", "box", "heatmap"} and all(torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()
    assert head.decoder.cross_attention.in_proj_weight.grad.abs().sum() > 0
    head.eval()
    results = head.decode(head(torch.randn(2, 8, 32, 32)))
    assert len(results) == 2 and results[0]["boxes"].shape[1] == 9
    assert np.all(np.diff(results[0]["scores"].numpy()) <= 0)


def test_box_corners_follow_the_nuscenes_order():
    from calibkit.boxes import box_corners

    corners = box_corners(np.array([[1.0, 2.0, 3.0, 4.0, 2.0, 1.0, math.pi / 2, 0.0, 0.0]]))[0]
    # yaw 90 deg: length along +y; corner 0 = front-left-top = (x - w/2, y + l/2, z + h/2)
    np.testing.assert_allclose(corners[0], [0.0, 4.0, 3.5], atol=1e-12)
    np.testing.assert_allclose(corners[6], [2.0, 0.0, 2.5], atol=1e-12)  # rear-right-bottom
    np.testing.assert_allclose(corners.mean(0), [1.0, 2.0, 3.0], atol=1e-12)
