"""The paper's other rows: Cylinder3D, PolarBEVFusion, DAL, CMT / CMT-L, DAP-BEVDet (Large), FisheyeBEVDet and the
ResNet-18 / 4-camera DAP-BEVDet. Their parts in closed form (cylindrical partition, asymmetric kernels, polar fusion,
DAL's gradient split, the ResNet-18 trunk, CMT's ray coordinates, masking and decoding), the sparse backends against
each other, and tiny models overfitting converted replicas through ``fusionkit train`` / ``fusionkit test`` and the
eval package (as GA-HF's overfit test does)."""
import dataclasses
import json
import math

import pytest
import torch
import torchvision

from converters.cli import main as convertkit
from eval.api import evaluate, resolve_config
from fusion.cli import main
from fusion.configs import build_config
from fusion.geometry.grids import CartesianGrid, PolarGrid
from fusion.models.detector import Detector
from fusion.models.heads import box_coding
from fusion.models.heads.cmt import ray_coordinates, sine_encoding
from fusion.models.image_backbone import ImageBackbone
from fusion.models.lidar.cylinder import ALONG_PHI, ALONG_RHO, AsymmetricBlock, CylinderEncoder, cylindrical
from fusion.ops.sparse_conv import SparseConv3d, SparseTensor
from fusion_testing import synthetic_batch

TINY_CAR_RANGE = 12.0  # m: the tiny grids span +-12.8 m (kitti360) and +-12 m (fisheye3dod)


def test_cylindrical_coordinates_closed_form():
    points = torch.tensor([[2.0, 0.0, 0.5, 0.1], [0.0, 3.0, -1.0, 0.2], [-4.0, 0.0, 0.0, 0.3], [1.0, -1.0, 2.0, 0.4]],
                          dtype=torch.float64)
    phi, rho, z = cylindrical(points).unbind(1)
    torch.testing.assert_close(phi, torch.tensor([0.0, math.pi / 2, -math.pi, -math.pi / 4], dtype=torch.float64))
    torch.testing.assert_close(rho, torch.tensor([2.0, 3.0, 4.0, math.sqrt(2)], dtype=torch.float64))
    torch.testing.assert_close(z, points[:, 2])  # straight behind (phi = pi) lands in [-pi, pi) as -pi


def test_cylinder_voxels_are_the_polar_cells_subdivided():
    """Two stages: each polar cell holds 4 x 4 (rho, phi) voxels; a point's voxel is floor of its (z, rho, phi)."""
    grid = PolarGrid(0.0, 8.0, 4, 8, -2.0, 2.0)
    encoder = CylinderEncoder(4, grid, voxel_z=1.0, point_channels=(4,), stages=(4, 4), backend="torch")
    assert encoder.shape == (4, 16, 32) and encoder.out_shape == (1, 4, 8)
    rho = torch.tensor([0.3, 2.6, 5.1, 7.9])
    phi = torch.tensor([-3.0, -0.7, 0.2, 3.1])
    z = torch.tensor([-1.5, -0.2, 0.4, 1.9])
    points = torch.stack([rho * torch.cos(phi), rho * torch.sin(phi), z, torch.ones(4)], 1)
    _, coords = encoder.eval().voxel_features(points, torch.zeros(4, dtype=torch.long))
    expected = torch.stack([torch.zeros(4), torch.floor(z + 2.0), torch.floor(rho / 0.5),
                            torch.floor((phi + math.pi) / (2 * math.pi / 32))], 1).long()
    order = torch.argsort(coords[:, 2])
    assert torch.equal(coords[order], expected)


@pytest.mark.parametrize("kernel,reached,missed",
                         [(ALONG_PHI, (1, 1, 2), (1, 2, 1)), (ALONG_RHO, (1, 2, 1), (1, 1, 2))])
def test_asymmetric_kernels_reach_only_their_axes(kernel, reached, missed):
    """Sites ``(z, rho, phi)``: the (3, 1, 3) kernel mixes a site with its azimuth neighbour, not its radial one;
    the (3, 3, 1) kernel the other way round; both reach across z."""
    coords = torch.tensor([[0, 1, 1, 1], [0, *reached], [0, *missed], [0, 2, 1, 1]])
    features = torch.randn(4, 2, requires_grad=True)
    conv = SparseConv3d(2, 3, kernel, submanifold=True)
    out = conv(SparseTensor(features, coords, (3, 3, 3), 1))
    (grad,) = torch.autograd.grad(out.features[0].sum(), features)
    assert grad[1].abs().sum() > 0 and grad[3].abs().sum() > 0  # the neighbour on the kernel's axis, and across z
    assert torch.equal(grad[2], torch.zeros(2))
    block = AsymmetricBlock(2, 3, "k")
    assert [m[0].conv.kernel_size for m in (block.phi_first, block.rho_first)] == [ALONG_PHI, ALONG_RHO]


def test_cylinder_encoder_on_spconv_matches_the_torch_backend():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # spconv's CPU kernels race with more threads
    try:
        torch.manual_seed(0)
        config = build_config("cylinder3d", "kitti360", "tiny")
        batch = synthetic_batch(config)
        model = Detector(config).eval()
        encoder = model.lidar_encoder
        outputs = {}
        for backend in ("torch", "spconv"):
            encoder.backend = backend
            outputs[backend] = encoder(batch.points, batch.point_batch, batch.batch_size)
        assert outputs["torch"].shape == (2, encoder.out_channels, *config.lidar.polar_grid(config.bev).shape)
        assert outputs["torch"].abs().sum() > 0
        torch.testing.assert_close(outputs["spconv"], outputs["torch"], rtol=1e-4, atol=1e-5)
    finally:
        torch.set_num_threads(threads)


def test_polar_bevfusion_fuses_and_decodes_on_the_polar_grid():
    config = build_config("polar_bevfusion", "kitti360", "tiny")
    model = Detector(config).eval()
    polar = config.camera.polar_grid(config.bev)
    assert model.decodes_in_polar and model.lidar_encoder.grid == polar and model.warp.polar == polar
    seen = []
    model.fuser.register_forward_hook(lambda module, inputs, output: seen.append([x.shape for x in inputs]))
    with torch.no_grad():
        bev = model.bev_features(synthetic_batch(config))
    padded = (polar.n_rho, polar.n_phi + 2 * model.azimuth_pad)  # both streams polar, wrapped in azimuth
    assert [tuple(shape[-2:]) for shape in seen[0]] == [padded, padded]
    assert bev.shape[-2:] == config.bev.grid().shape  # warped to the Cartesian head
    other = dataclasses.replace(config, camera=dataclasses.replace(config.camera, polar_sectors=16))
    with pytest.raises(ValueError, match="same polar cells"):
        Detector(other)
    own_slab = dataclasses.replace(config, camera=dataclasses.replace(config.camera, frustum_z=(-10.0, 10.0)))
    assert Detector(own_slab).decodes_in_polar  # the camera-stream recipe's z range leaves the cells as they are


def test_cylinder3d_decodes_in_polar_and_warps_for_the_head():
    config = build_config("cylinder3d", "kitti360", "tiny")
    model = Detector(config)
    assert model.decodes_in_polar and model.warp.polar == model.lidar_encoder.grid
    assert config.lidar.cylinder_stages and build_config("cylinder3d", "kitti360", "full").lidar.cylinder_stages


def test_dal_box_loss_sends_no_gradient_into_the_camera_stream():
    torch.manual_seed(0)
    config = build_config("dal", "kitti360", "tiny")
    model = Detector(config).train()
    losses = model(synthetic_batch(config))
    camera = [p for part in (model.image_backbone, model.view_transform) for p in part.parameters()]
    for name, touches_camera in (("box", False), ("heatmap", True)):
        grads = torch.autograd.grad(losses[name], camera, retain_graph=True, allow_unused=True)
        total = sum(float(g.abs().sum()) for g in grads if g is not None)
        assert (total > 0) == touches_camera, name
    lidar = torch.autograd.grad(losses["box"], list(model.lidar_encoder.parameters()), allow_unused=True)
    assert sum(float(g.abs().sum()) for g in lidar if g is not None) > 0


def test_resnet18_trunk_is_torchvisions_resnet18():
    reference = torchvision.models.resnet18(weights=None).state_dict()
    backbone = ImageBackbone(64, 32, trunk="resnet18")
    backbone.trunk.load_state_dict({k: v for k, v in reference.items() if not k.startswith("fc.")})
    narrow = ImageBackbone(8, 16, trunk="resnet18")
    features = narrow(torch.rand(1, 4, 3, 64, 96))
    assert features.shape == (1, 4, 16, 4, 6)
    with pytest.raises(ValueError, match="camera.backbone"):
        ImageBackbone(8, 16, trunk="resnet34")


def test_paper_rows_differ_where_their_designs_say():
    base = build_config("dap_bevdet", "kitti360", "full")
    large = build_config("dap_bevdet_large", "kitti360", "full")
    assert large.camera.input_size == tuple(2 * side for side in base.camera.input_size) == (1408, 512)
    fisheye = build_config("fisheye_bevdet", "fisheye3dod", "full")
    assert (fisheye.camera.backbone, fisheye.camera.num_cameras, fisheye.camera.grid, fisheye.camera.mean_pool,
            fisheye.head.kind) == ("resnet18", 4, "cartesian", True, "transfusion")
    dap18 = build_config("dap_bevdet_r18", "fisheye3dod", "full")
    assert (dap18.camera.backbone, dap18.camera.num_cameras, dap18.camera.grid) == ("resnet18", 4, "polar")
    assert dap18.camera.decode_in_polar and dap18.camera.input_size == (800, 384)
    assert build_config("dal", "kitti360", "full").head.kind == "dal"
    assert build_config("polar_bevfusion", "kitti360", "small").lidar.cylinder_stages == ()  # polar pillars
    assert build_config("polar_bevfusion", "kitti360", "full").lidar == build_config("cylinder3d", "kitti360",
                                                                                      "full").lidar


def _replica(root, dataset):
    assert convertkit(["synth", dataset, str(root / "replica"), "--frames", "8", "--seed", "2", "--scale", "0.25",
                       "--quiet"]) == 0
    assert convertkit([dataset, str(root / "replica"), str(root / "store"), "--quiet"]) == 0
    return root / "store"


@pytest.fixture(scope="module")
def kitti360_replica(tmp_path_factory):
    return _replica(tmp_path_factory.mktemp("paper-kitti360"), "kitti360")


@pytest.fixture(scope="module")
def fisheye3dod_replica(tmp_path_factory):
    return _replica(tmp_path_factory.mktemp("paper-fisheye3dod"), "fisheye3dod")


def _overfit_car_ap(name, dataset, store, steps, out):
    """Car AP on the 4 training frames of a replica after ``steps`` tiny training steps on them (CLI train / test)."""
    split = f"{dataset}_train"
    assert main(["train", "--config", name, "--dataset", dataset, "--size", "tiny", "--data", str(store),
                 "--out", str(out), "--split", split, "--max-steps", str(steps), "--batch-size", "4", "--lr", "3e-3",
                 "--warmup-steps", "0", "--no-augment", "--precise-bn", "1"]) == 0
    results = out / "results.json"
    assert main(["test", "--checkpoint", str(out / "checkpoint.pt"), "--data", str(store), "--split", split,
                 "--out", str(results)]) == 0
    car = "car" if dataset == "kitti360" else "Car"
    ranges = dict(resolve_config(dataset).class_range, **{car: TINY_CAR_RANGE})
    result = evaluate(str(store), json.loads(results.read_text()), preset=dataset, config={"class_range": ranges},
                      split=split)
    assert result.counts()["gt"][car] >= 4
    return result.mean_dist_aps[car], result.label_tp_errors[car]["trans_err"]


@pytest.mark.parametrize("name", ["cylinder3d", "dal", "polar_bevfusion"])
def test_tiny_lidar_rows_overfit_four_replica_frames(name, kitti360_replica, tmp_path):
    """Car AP >= 0.9 after 20 steps (0.99 for each when written)."""
    ap, translation = _overfit_car_ap(name, "kitti360", kitti360_replica, 20, tmp_path / "run")
    assert ap >= 0.9 and translation < 0.5


def test_tiny_resnet18_four_camera_dap_bevdet_overfits_four_replica_frames(fisheye3dod_replica, tmp_path):
    """Camera only, 4 fisheyes of the Fisheye3DOD replica: car AP >= 0.9 after 40 steps."""
    ap, translation = _overfit_car_ap("dap_bevdet_r18", "fisheye3dod", fisheye3dod_replica, 40, tmp_path / "run")
    assert ap >= 0.9 and translation < 0.5


def test_cmt_ray_coordinates_closed_form():
    """A camera 1 m left of the ego origin looking along ego x: points at 2 and 4 m along its optical axis and along
    a ray 90 deg off-axis (camera x = ego -y), normalised to the BEV box [-8, 8) x [-8, 8) x [-2, 2)."""
    grid = CartesianGrid(-8.0, 8.0, -8.0, 8.0, 1.0, 1.0, -2.0, 2.0)
    cam_to_ego = torch.eye(4)
    cam_to_ego[:3, :3] = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # x right, y down, z fwd
    cam_to_ego[1, 3] = 1.0
    rays = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]).view(1, 1, 1, 2, 3)
    coordinates = ray_coordinates(rays, cam_to_ego.view(1, 1, 4, 4), torch.tensor([2.0, 4.0]), grid)
    ego = torch.tensor([[[2.0, 1.0, 0.0], [4.0, 1.0, 0.0]], [[0.0, -1.0, 0.0], [0.0, -3.0, 0.0]]])
    expected = (ego - torch.tensor([-8.0, -8.0, -2.0])) / torch.tensor([16.0, 16.0, 4.0])
    torch.testing.assert_close(coordinates, expected.view(1, 2, 6))


def test_cmt_ignores_image_tokens_with_invalid_rays():
    torch.manual_seed(0)
    config = build_config("cmt", "kitti360", "tiny")
    model = Detector(config).eval()
    batch = synthetic_batch(config)
    features = torch.randn(2, 2, config.camera.fpn_channels, *batch.rays.shape[2:4])
    bev = torch.randn(2, model.neck.out_channels, *config.bev.grid().shape)
    valid = batch.ray_valid.clone()
    valid[:, :, :, :2] = False  # the two left feature columns of every camera
    image = lambda f: (f, batch.rays, valid, batch.cam_to_ego)  # noqa: E731
    with torch.no_grad():
        base = model.head(bev, image(features))["class_logits"]
        hidden = features.clone()
        hidden[..., :2] = 100 * torch.randn_like(hidden[..., :2])
        torch.testing.assert_close(model.head(bev, image(hidden))["class_logits"], base)
        seen = features.clone()
        seen[..., 2:] = 100 * torch.randn_like(seen[..., 2:])
        assert not torch.allclose(model.head(bev, image(seen))["class_logits"], base)
        assert not torch.allclose(model.head(bev)["class_logits"], base)  # CMT-L's form: BEV tokens only


def test_cmt_decodes_a_query_to_its_box():
    config = build_config("cmt_l", "kitti360", "tiny")
    head = Detector(config).head
    grid = config.bev.grid()
    box = torch.tensor([[3.0, -2.0, 0.5, 4.0, 1.8, 1.5, 0.7, 1.0, -0.5]])
    code = box_coding.encode(box, torch.zeros(1, 2), grid)
    logits = torch.full((1, 3, len(config.class_names)), -9.0)
    logits[0, 1, 0] = 4.0
    output = {"class_logits": logits, "centres": code[:, :2].expand(3, -1)[None],
              "codes": torch.cat([torch.zeros(1, 2), code[:, 2:]], 1).expand(3, -1)[None]}
    (decoded,) = head.decode(output)
    assert decoded["labels"][0] == 0 and torch.sigmoid(torch.tensor(4.0)) == decoded["scores"][0]
    torch.testing.assert_close(decoded["boxes"][0], box[0])


def test_cmt_sine_encoding_stops_at_the_grids_nyquist_rate():
    encoding = sine_encoding(torch.tensor([[0.25]]), 2)  # periods 1 and 1/2 of the BEV box
    torch.testing.assert_close(encoding, torch.tensor([[1.0, 0.0, 0.0, -1.0]]), atol=1e-6, rtol=0)
    head = Detector(build_config("cmt_l", "kitti360", "tiny")).head
    assert head.grid.nx == 32 and head.frequencies == 5  # 2^4 = 16 periods over 32 cells: one per 2 cells
