"""The camera stream's diagnostics and training recipes, each against a constructed case: LiDAR depth targets of
points placed on known rays, distributions of known entropy, a known depth error, a known discarded share, the
camera BEV zeroed by hand, ``--init-from`` key matching, per-part learning rates and the frustum's z range."""
import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from fusion.cli import load_trained_model, main
from fusion.configs import build_config
from fusion.data.dataset import StoreDataset
from fusion.diagnostics import CameraDiagnostics, best_constant_error, lifted_mass, normalised_entropy
from fusion.geometry.depth_targets import camera_depth_targets, depth_targets
from fusion.geometry.frustum import frustum_points
from fusion.geometry.rays import z_depth_rays
from fusion.inference import predict_submission
from fusion.models.detector import Detector
from fusion.training.checkpoint import load_checkpoint
from fusion.training.init_from import load_matching
from fusion.training.loop import TrainOptions, build_optimizer, train
from fusion_store import write_store
from fusion_testing import equidistant_rays, lateral_rig, synthetic_batch


def replace_camera(config, **changes):
    import dataclasses

    return dataclasses.replace(config, camera=dataclasses.replace(config.camera, **changes))


# --- LiDAR depth targets -----------------------------------------------------------------------------------------

def ego_points(rays, cam_to_ego, pixels, depths):
    """Ego-frame points at ``depth`` along the ray of each ``(i, j)`` pixel."""
    out = []
    for (i, j), depth in zip(pixels, depths):
        q = torch.cat([depth * rays[i, j], torch.ones(1, dtype=rays.dtype)])
        out.append((cam_to_ego @ q)[:3])
    return torch.stack(out)


@pytest.mark.parametrize("scale", [1.0, 1.05])  # the BEV augmentation scales cam_to_ego
def test_depth_targets_of_points_on_known_rays(scale):
    rays, valid = equidistant_rays(6, 9, focal=9 / math.radians(190.0))
    cam_to_ego = torch.eye(4, dtype=torch.float64)
    cam_to_ego[:3, :3] = scale * torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cam_to_ego[:3, 3] = torch.tensor([0.5, 0.2, 1.6])
    pixels = [(1, 1), (2, 4), (4, 7), (2, 4), (3, 1)]
    depths = [3.0, 7.5, 12.0, 20.0, 40.0]  # the second point on (2, 4) is occluded by the first
    points = ego_points(rays, cam_to_ego, pixels, depths)
    # a point a quarter of the way from pixel (3, 1)'s ray to its neighbour's falls in (3, 1)'s footprint
    direction = 0.75 * rays[3, 1] + 0.25 * rays[3, 2]
    direction = direction / direction.norm()
    nudged = (cam_to_ego @ torch.cat([5.0 * direction, torch.ones(1, dtype=rays.dtype)]))[None, :3]
    target = camera_depth_targets(torch.cat([points, nudged]), rays, valid, cam_to_ego)
    expected = torch.zeros(6, 9, dtype=torch.float64)
    expected[1, 1], expected[2, 4], expected[4, 7] = 3.0, 7.5, 12.0
    expected[3, 1] = 5.0 * float(direction @ rays[3, 1])  # the nearest point of the ray, not the range
    assert (target[valid] > 0).sum() == 4
    assert valid[1, 1] and valid[4, 7]
    torch.testing.assert_close(target, expected, rtol=1e-9, atol=1e-9)


def test_depth_targets_ignore_points_between_the_footprints_and_invalid_rays():
    rays, valid = equidistant_rays(4, 6, focal=6 / math.radians(190.0))
    cam_to_ego = torch.eye(4, dtype=torch.float64)
    valid[1, 1] = False
    on_invalid = ego_points(rays, cam_to_ego, [(1, 1)], [6.0])  # nearest ray is invalid; the next is a spacing off
    far_off = torch.tensor([[0.0, 0.0, -10.0]], dtype=torch.float64)  # behind a 190-degree lens: no ray near it
    target = camera_depth_targets(torch.cat([on_invalid, far_off]), rays, valid, cam_to_ego)
    assert (target == 0).all()


def test_z_depth_targets_are_the_camera_z():
    rays, valid = equidistant_rays(4, 6, focal=6 / math.radians(120.0), fov_deg=120.0)
    cam_to_ego = torch.eye(4, dtype=torch.float64)
    points = ego_points(rays, cam_to_ego, [(0, 1), (3, 5)], [4.0, 9.0])
    z_rays, z_valid = z_depth_rays(rays, valid)
    target = camera_depth_targets(points, z_rays, z_valid, cam_to_ego)
    torch.testing.assert_close(target[0, 1], points[0, 2])
    torch.testing.assert_close(target[3, 5], points[1, 2])


def test_batched_depth_targets_use_each_samples_points():
    rays, valid, cam_to_ego = lateral_rig(4, 6, focal=6 / math.radians(190.0))
    points = ego_points(rays[0], cam_to_ego[0], [(1, 2)], [5.0])  # in front of the left camera of sample 0 only
    batched = [t[None].expand(2, *t.shape) for t in (rays, valid, cam_to_ego)]
    targets = depth_targets(points, torch.tensor([0]), *batched)
    assert targets.shape == (2, 2, 4, 6)
    assert float(targets[0, 0, 1, 2]) == pytest.approx(5.0)
    assert (targets[0, 0] > 0).sum() == 1 and (targets[1] == 0).all()


# --- diagnostics --------------------------------------------------------------------------------------------------

def test_normalised_entropy_of_known_distributions():
    probabilities = torch.tensor([[0.25, 0.25, 0.25, 0.25], [1.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.0, 0.0]])
    torch.testing.assert_close(normalised_entropy(probabilities, dim=1), torch.tensor([1.0, 0.0, 0.5]))


def test_best_constant_minimises_the_median_error():
    rng = np.random.default_rng(0)
    for targets in (rng.uniform(1, 50, 101), np.concatenate([rng.normal(8, 1, 60), rng.uniform(20, 60, 41)]),
                    rng.uniform(1, 50, 100)):
        constant, error = best_constant_error(targets)
        candidates = np.linspace(0, 60, 60001)
        brute = np.array([np.median(np.abs(targets - c)) for c in candidates])
        assert error == pytest.approx(np.median(np.abs(targets - constant)))
        assert error <= brute.min() + 1e-9


def test_lifted_mass_outside_the_grid():
    probabilities = torch.zeros(1, 1, 2, 1, 2)  # [B, N, D, h, w]
    probabilities[0, 0, :, 0, 0] = torch.tensor([0.25, 0.75])
    probabilities[0, 0, :, 0, 1] = torch.tensor([0.5, 0.5])
    index = torch.tensor([[3, 9, 9, 1]])  # order [N, D, h, w]: (d0, px0), (d0, px1), (d1, px0), (d1, px1); 9 = out
    valid = torch.tensor([[[[True, True]]]])
    assert lifted_mass(probabilities, index, valid, 9) == (0.5 + 0.75, 2.0)
    valid[..., 1] = False
    assert lifted_mass(probabilities, index, valid, 9) == (0.75, 1.0)


def test_diagnostics_of_a_known_depth_distribution():
    """Every pixel puts all its mass in bin k: entropy 0 and the depth error is |depth_k - target| exactly."""
    config = build_config("dap_bevdet", "kitti360", "tiny")
    model = Detector(config).eval()
    transform = model.view_transform
    k = 3
    with torch.no_grad():
        transform.depthnet.weight.zero_()
        transform.depthnet.bias.zero_()
        transform.depthnet.bias[k] = 60.0
    batch = synthetic_batch(config, batch_size=2, points=4000)
    diagnostics = CameraDiagnostics()
    diagnostics.add(model, batch)
    figures = diagnostics.result()
    targets = depth_targets(batch.points, batch.point_batch, batch.rays, batch.ray_valid, batch.cam_to_ego)
    counted = transform.depth_bin(targets) >= 0
    assert counted.sum() > 20
    errors = (float(transform.depths[k]) - targets[counted]).abs().double().numpy()
    assert figures["depth_entropy"] == pytest.approx(0.0, abs=1e-6)
    assert figures["depth_error"] == pytest.approx(np.median(errors), abs=1e-4)
    assert figures["depth_error_constant"] == pytest.approx(best_constant_error(targets[counted].numpy())[1])
    assert figures["depth_targets"] == counted.sum()
    stream = model.camera_stream(batch)
    discarded = (stream.index.view(2, 2, -1, *batch.ray_valid.shape[-2:])[:, :, k] == transform.grid.num_cells)
    expected = float((discarded & batch.ray_valid).sum()) / float(batch.ray_valid.sum())
    assert figures["outside_mass"] == pytest.approx(expected, abs=1e-6)


def test_camera_ablation_equals_a_hand_zeroed_camera_bev():
    config = build_config("ga_hf_c", "kitti360", "tiny")
    torch.manual_seed(0)
    model = Detector(config).eval()
    batch = synthetic_batch(config, batch_size=2)
    model.ablate = "camera"
    ablated = model.predict(batch)
    model.ablate = None
    full = model.predict(batch)
    polar = model.camera_bev(batch)
    model.camera_bev = lambda b: torch.zeros_like(polar)
    by_hand = model.predict(batch)
    for a, b, c in zip(ablated, by_hand, full):
        torch.testing.assert_close(a["scores"], b["scores"])
        torch.testing.assert_close(a["boxes"], b["boxes"])
    assert any(a["scores"].shape != c["scores"].shape or not torch.allclose(a["scores"], c["scores"])
               for a, c in zip(ablated, full))


def batch_norm_state(model):
    return {name: tensor.clone() for name, tensor in model.state_dict().items()
            if name.endswith(("running_mean", "running_var", "num_batches_tracked"))}


def test_camera_only_loss_is_the_lidar_ablated_head_loss_and_keeps_bn_statistics():
    """``camera_only`` equals the weighted head loss of the same model with the LiDAR BEV zeroed and eval-mode BN
    after the streams (their running statistics as the full pass left them); the running BN statistics end as after
    a pass without it; the other losses are unchanged."""
    base = build_config("ga_hf_c", "kitti360", "tiny")
    batch = synthetic_batch(base, batch_size=2)
    torch.manual_seed(0)
    plain = Detector(base).train()
    initial = {k: v.clone() for k, v in plain.state_dict().items()}
    plain_losses = plain.loss(batch)
    plain_statistics = batch_norm_state(plain)
    weighted = Detector(replace_camera(base, camera_only_loss_weight=0.5)).train()
    weighted.load_state_dict(initial)
    losses = weighted.loss(batch)
    for key, value in plain_losses.items():
        if key != "total":
            torch.testing.assert_close(losses[key], value)
    torch.testing.assert_close(losses["total"], plain_losses["total"] + losses["camera_only"])
    for name, tensor in batch_norm_state(weighted).items():
        torch.testing.assert_close(tensor, plain_statistics[name], msg=name)
    by_hand = Detector(base).train()
    by_hand.load_state_dict(initial)
    by_hand.loss(batch)  # the full pass moves the running statistics the camera-only pass then uses
    for part in (by_hand.fuser, by_hand.decoder, by_hand.neck, by_hand.head):
        for module in part.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.eval()
    by_hand.ablate = "lidar"
    expected = {k: v for k, v in by_hand.loss(batch).items() if k != "total"}
    assert losses["camera_only"].item() > 0
    torch.testing.assert_close(losses["camera_only"], 0.5 * sum(expected.values()))


def test_camera_only_loss_reaches_the_image_backbone_and_not_the_lidar_encoder():
    """The camera-only term's gradient reaches the image backbone, and not the LiDAR encoder whose BEV it zeroes."""
    config = replace_camera(build_config("ga_hf_c", "kitti360", "tiny"), camera_only_loss_weight=1.0)
    torch.manual_seed(0)
    model = Detector(config).train()
    model.loss(synthetic_batch(config, batch_size=2))["camera_only"].backward()
    image_gradient = sum(p.grad.abs().sum() for p in model.image_backbone.parameters() if p.grad is not None)
    lidar_gradient = sum(p.grad.abs().sum() for p in model.lidar_encoder.parameters() if p.grad is not None)
    assert image_gradient > 0 and lidar_gradient == 0


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    """A tiny GA-HF and CenterPoint trained 3 steps each on a 4-frame toy store through ``fusionkit train``."""
    root = tmp_path_factory.mktemp("camera-stream")
    store = root / "store"
    write_store(store, scenes=(("toy_a", 4),), cars=2, seed=3)
    common = ["--dataset", "kitti360", "--size", "tiny", "--data", str(store), "--split", "toy_a",
              "--max-steps", "3", "--batch-size", "2", "--no-augment", "--precise-bn", "0"]
    assert main(["train", "--config", "centerpoint", *common, "--out", str(root / "centerpoint")]) == 0
    assert main(["train", "--config", "ga_hf_c", *common, "--out", str(root / "ga_hf"), "--validate-every", "3",
                 "--val-split", "toy_a"]) == 0
    return root, store


def test_fusionkit_test_ablate_camera_matches_the_zeroed_model(toy_run, capsys):
    root, store = toy_run
    checkpoint = str(root / "ga_hf" / "checkpoint.pt")
    out = root / "ablated.json"
    assert main(["test", "--checkpoint", checkpoint, "--data", str(store), "--split", "toy_a", "--out", str(out),
                 "--ablate", "camera"]) == 0
    assert "camera depth: entropy" in capsys.readouterr().out
    submission = json.loads(out.read_text())
    assert submission["meta"]["ablation"] == "camera" and submission["meta"]["use_camera"] is False
    model, config = load_trained_model(checkpoint)
    real_stream = model.camera_stream

    def zeroed_stream(batch):  # the camera BEV zeroed by hand, depth logits and splat index kept
        stream = real_stream(batch)
        return dataclasses.replace(stream, bev=torch.zeros_like(stream.bev))

    model.camera_stream = zeroed_stream
    expected = predict_submission(model, StoreDataset(store, "toy_a", config), progress=False)
    assert submission["results"] == json.loads(json.dumps(expected["results"]))


def test_one_pass_gives_each_ablations_submission_and_the_diagnostics(toy_run):
    """``predict_submissions`` decodes each ablation from one camera stream and LiDAR BEV per batch: the same boxes
    as a model run once per ablation, and the same diagnostics as a separate pass."""
    from fusion.diagnostics import CameraDiagnostics, camera_diagnostics
    from fusion.inference import predict_submissions

    root, store = toy_run
    model, config = load_trained_model(str(root / "ga_hf" / "checkpoint.pt"))
    dataset = StoreDataset(store, "toy_a", config)
    diagnostics = CameraDiagnostics()
    together = predict_submissions(model, dataset, (None, "camera", "lidar"), progress=False, diagnostics=diagnostics)
    for ablation in (None, "camera", "lidar"):
        alone = predict_submission(model, dataset, progress=False, ablate=ablation)
        assert together[ablation]["meta"] == alone["meta"]
        assert together[ablation]["results"].keys() == alone["results"].keys()
        for token, boxes in alone["results"].items():
            assert len(together[ablation]["results"][token]) == len(boxes)
            for ours, theirs in zip(together[ablation]["results"][token], boxes):
                assert ours["detection_name"] == theirs["detection_name"]
                np.testing.assert_allclose(ours["translation"], theirs["translation"], atol=1e-5)
                assert ours["detection_score"] == pytest.approx(theirs["detection_score"], abs=1e-6)
    assert diagnostics.result() == pytest.approx(camera_diagnostics(model, dataset), nan_ok=True)


def test_validation_rows_carry_the_camera_diagnostics_and_contribution(toy_run):
    import csv

    root, _ = toy_run
    with open(root / "ga_hf" / "losses.csv") as handle:
        (row,) = [r for r in csv.DictReader(handle) if r.get("val/NDS")]
    for key in ("val/camera/depth_entropy", "val/camera/depth_error", "val/camera/depth_error_constant",
                "val/camera/outside_mass", "val/camera_contribution/NDS", "val/lidar_contribution/NDS",
                "grad/image_backbone", "grad/lidar_encoder", "grad/fuser", "grad/head"):
        assert math.isfinite(float(row[key])), key
    assert 0 < float(row["val/camera/depth_entropy"]) <= 1


def test_sector_contributions_are_the_sector_scores_with_and_without_the_camera(toy_run):
    from fusion.inference import evaluate_submission, validation_metrics

    root, store = toy_run
    model, config = load_trained_model(str(root / "ga_hf" / "checkpoint.pt"))
    dataset = StoreDataset(store, "toy_a", config)
    row = validation_metrics(model, dataset, store, "toy_a", "kitti360", sectors=4)
    ablated = evaluate_submission(predict_submission(model, dataset, progress=False, ablate="camera"), store, "toy_a",
                                  "kitti360", sectors=4)
    for name, subset in ablated.sectors.items():
        assert row[f"camera_contribution/NDS {name}"] == pytest.approx(row[f"NDS {name}"] - subset.nd_score)


# --- training recipes ---------------------------------------------------------------------------------------------

def test_init_from_loads_exactly_the_matching_tensors(toy_run, capsys):
    root, store = toy_run
    source = load_checkpoint(root / "centerpoint" / "checkpoint.pt")["model"]
    torch.manual_seed(5)
    model = Detector(build_config("ga_hf_c", "kitti360", "tiny"))
    fresh = {k: v.clone() for k, v in model.state_dict().items()}
    report = load_matching(model, source)
    same = {k for k in fresh if k in source and source[k].shape == fresh[k].shape}
    assert set(report.loaded) == same and same
    assert set(report.mismatched) == {k for k in fresh if k in source and k not in same}
    assert not report.mismatched and not report.unused  # the fused BEV has the LiDAR BEV's channels
    assert {k.split(".")[0] for k in report.loaded} == {"lidar_encoder", "decoder", "neck", "head"}
    assert set(report.new) == set(fresh) - set(source) and any(k.startswith("image_backbone") for k in report.new)
    assert set(report.unused) == set(source) - set(fresh)
    state = model.state_dict()
    for key in fresh:
        torch.testing.assert_close(state[key], source[key] if key in same else fresh[key])

    out = root / "two-stage"
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--split", "toy_a", "--max-steps", "2", "--batch-size", "2", "--no-augment", "--precise-bn", "0",
                 "--out", str(out), "--init-from", str(root / "centerpoint" / "checkpoint.pt"),
                 "--freeze-loaded"]) == 0
    printed = capsys.readouterr().out
    assert f"{len(same)} tensors loaded, {len(report.new)} new, {len(report.mismatched)} of another shape" in printed
    trained = load_checkpoint(out / "checkpoint.pt")
    frozen = set(trained["frozen"])
    parameters = {name for name, _ in model.named_parameters()}
    assert frozen == same & parameters
    for key in frozen:  # frozen tensors kept the first stage's values; only the others are optimised
        torch.testing.assert_close(trained["model"][key], source[key])
    optimised = sum(len(group["params"]) for group in trained["optimizer"]["param_groups"])
    assert optimised == len(parameters) - len(frozen) > 0


def test_per_part_learning_rates_end_up_in_the_optimizer_groups():
    model = Detector(build_config("ga_hf_c", "kitti360", "tiny"))
    options = TrainOptions(total_steps=10, lr=2e-3, lr_scale=(("image_backbone", 0.1), ("view_transform", 0.5)))
    optimizer, _ = build_optimizer(model, options)
    groups = {group["name"]: group for group in optimizer.param_groups}
    assert groups["image_backbone"]["initial_lr"] == pytest.approx(2e-4)
    assert groups["view_transform"]["initial_lr"] == pytest.approx(1e-3)
    assert groups["lidar_encoder"]["initial_lr"] == groups["head"]["initial_lr"] == pytest.approx(2e-3)
    grouped = [id(p) for group in optimizer.param_groups for p in group["params"]]
    assert sorted(grouped) == sorted(id(p) for p in model.parameters())  # every parameter exactly once
    assert {id(p) for p in groups["image_backbone"]["params"]} == {id(p) for p in model.image_backbone.parameters()}
    with pytest.raises(ValueError, match="unknown part 'camera'"):
        build_optimizer(model, TrainOptions(total_steps=10, lr_scale=(("camera", 0.1),)))


@pytest.mark.parametrize("value,message", [("image_backbone", "expected PART=FACTOR"),
                                           ("backbone=0.1", "unknown part 'backbone'"),
                                           ("head=-1", "must be a finite number")])
def test_bad_lr_scale_is_one_line_exit_2(toy_run, value, message, capsys):
    root, store = toy_run
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--split", "toy_a", "--max-steps", "1", "--out", str(root / "bad"), "--lr-scale", value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_frustum_z_range_changes_which_points_are_discarded():
    base = build_config("ga_hf_c", "kitti360", "tiny")
    wide = replace_camera(base, frustum_z=(-10.0, 10.0))
    rays, valid, cam_to_ego = lateral_rig(4, 6, focal=6 / math.radians(190.0))
    narrow_index = Detector(base).view_transform.geometry(rays.float(), valid, cam_to_ego.float())
    wide_model = Detector(wide)
    wide_index = wide_model.view_transform.geometry(rays.float(), valid, cam_to_ego.float())
    assert wide_model.view_transform.grid.z0 == -10.0 and wide_model.view_transform.grid.z1 == 10.0
    points = frustum_points(rays, cam_to_ego, wide_model.view_transform.depths.double())  # [N, D, h, w, 3]
    z = points[..., 2].reshape(-1)
    cells = wide_model.view_transform.grid.num_cells
    kept_wide, kept_narrow = wide_index != cells, narrow_index != cells
    assert (kept_narrow & ~kept_wide).sum() == 0
    gained = kept_wide & ~kept_narrow
    assert gained.sum() > 0
    assert (((z[gained] < base.bev.z0) | (z[gained] >= base.bev.z1))).all()  # exactly the points outside the slab
    assert ((z[kept_wide & (z >= base.bev.z0) & (z < base.bev.z1)]).numel() == kept_narrow.sum())
    with pytest.raises(ValueError, match="camera.frustum_z"):
        Detector(replace_camera(base, frustum_z=(3.0, -5.0)))


@pytest.fixture(scope="module")
def replica_store(tmp_path_factory):
    """A simulated KITTI-360 replica (8 frames, quarter scale) converted by the real converter."""
    from converters.cli import main as convertkit

    root = tmp_path_factory.mktemp("depth-replica")
    assert convertkit(["synth", "kitti360", str(root / "replica"), "--frames", "8", "--seed", "2", "--scale", "0.25",
                       "--quiet"]) == 0
    assert convertkit(["kitti360", str(root / "replica"), str(root / "store"), "--quiet"]) == 0
    return root / "store"


def test_depth_supervision_learns_depth_better_than_a_constant(replica_store, tmp_path):
    """A tiny camera-only model with LiDAR depth supervision beats the best constant depth on the replica's
    training frames within 40 steps (ratio 0.61 when written); the same run without it collapses its depth
    distributions (entropy ~0.002) and does no better than the constant (ratio 1.00)."""
    from fusion.diagnostics import camera_diagnostics

    base = build_config("dap_bevdet", "kitti360", "tiny")
    options = TrainOptions(total_steps=40, batch_size=2, lr=3e-3, warmup_steps=0, progress=False)
    figures = {}
    for weight in (1.0, 0.0):
        config = replace_camera(base, depth_loss_weight=weight)
        dataset = StoreDataset(replica_store, "kitti360_train", config)
        model = train(config, dataset, tmp_path / f"weight-{weight}", options)["model"]
        figures[weight] = camera_diagnostics(model, dataset)
    supervised, unsupervised = figures[1.0], figures[0.0]
    assert supervised["depth_targets"] >= 100
    assert supervised["depth_error_ratio"] < 0.85, supervised
    assert unsupervised["depth_error_ratio"] > 0.95 and unsupervised["depth_entropy"] < 0.1, unsupervised


@pytest.mark.parametrize("content,message", [(None, "checkpoint not found"), (b"not a checkpoint",
                                                                              "not a readable checkpoint")])
def test_unreadable_init_from_is_one_line_exit_2(toy_run, tmp_path, content, message, capsys):
    root, store = toy_run
    path = tmp_path / "first-stage.pt"
    if content is not None:
        path.write_bytes(content)
    assert main(["train", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "tiny", "--data", str(store),
                 "--split", "toy_a", "--max-steps", "1", "--out", str(root / "bad"), "--init-from", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and str(path) in err


def test_fusionkit_test_evaluate_prints_class_aps_and_contributions(toy_run, capsys):
    from eval.api import evaluate

    root, store = toy_run
    out = root / "full.json"
    assert main(["test", "--checkpoint", str(root / "ga_hf" / "checkpoint.pt"), "--data", str(store), "--split",
                 "toy_a", "--out", str(out), "--evaluate"]) == 0
    printed = capsys.readouterr().out
    result = evaluate(str(store), json.loads(out.read_text()), preset="kitti360", split="toy_a")
    assert f"car {result.mean_dist_aps['car']:.4f}" in printed.split("AP: ", 1)[1].splitlines()[0]
    assert "camera contribution (full minus camera zeroed): mAP" in printed
    assert "lidar contribution (full minus lidar zeroed): mAP" in printed
