"""The spconv backend against the pure-PyTorch sparse conv: same module and weights, same outputs, sites and
gradients; the SECOND encoder and a tiny detector on spconv; backend selection. Needs spconv installed (an
ImportError here is a failure, not a skip). spconv's CPU kernels race with more than one thread, so the comparisons
run single-threaded."""
import dataclasses

import pytest
import spconv.pytorch as spconv
import torch

from fusion.config import LidarConfig
from fusion.configs import build_config
from fusion.geometry.grids import CartesianGrid
from fusion.models.detector import Detector
from fusion.models.lidar.sparse_voxel import SparseVoxelEncoder
from fusion.ops import spconv_backend
from fusion.ops.sparse_conv import SparseConv3d, SparseTensor, dense
from fusion.ops.spconv_backend import check_backend, select_backend, to_spconv_tensor, to_spconv_weight
from fusion_testing import synthetic_batch

SHAPE = (9, 40, 40)
STAGES = ((4, 8), (8, 8), (8, 8), (8,))


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def random_sites(count=1500, batch_size=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    nz, ny, nx = SHAPE
    keys = torch.randperm(batch_size * nz * ny * nx, generator=g)[:count]
    coords = torch.stack([keys // (nz * ny * nx), keys // (ny * nx) % nz, keys // nx % ny, keys % nx], 1)
    return coords, torch.randn(count, 3, generator=g)


def run(conv, coords, features, backend, upstream):
    """Output sites (sorted), features there, and d/d(weight, bias, input) of ``<dense output, upstream>``."""
    features = features.clone().requires_grad_()
    conv.zero_grad()
    if backend == "torch":
        out = conv(SparseTensor(features, coords, SHAPE, 2))
        out_coords = out.coords
    else:
        out = conv(to_spconv_tensor(features, coords, SHAPE, 2))
        out_coords = out.indices.long()
    (dense(out.features, out_coords, upstream.shape[2:], 2) * upstream).sum().backward()
    nz, ny, nx = upstream.shape[2:]
    order = torch.argsort(((out_coords[:, 0] * nz + out_coords[:, 1]) * ny + out_coords[:, 2]) * nx + out_coords[:, 3])
    grads = [conv.weight.grad.clone(), None if conv.bias is None else conv.bias.grad.clone(), features.grad]
    return out_coords, out_coords[order], out.features.detach()[order], grads


@pytest.mark.parametrize("kernel,stride,padding,submanifold,bias", [
    (3, 1, None, True, True), ((3, 1, 3), 1, None, True, False), (3, 2, 1, False, False),
    (3, 2, (0, 1, 1), False, True), ((3, 1, 1), (2, 1, 1), 0, False, False)])
def test_spconv_matches_torch_forward_and_backward(one_thread, kernel, stride, padding, submanifold, bias):
    torch.manual_seed(0)
    coords, features = random_sites()
    conv = SparseConv3d(3, 5, kernel, stride, padding, submanifold, bias, indice_key="k" if submanifold else None)
    if bias:
        torch.nn.init.normal_(conv.bias)
    upstream = torch.randn(2, 5, *conv.output_shape(SHAPE))
    raw_torch, sites_torch, out_torch, grads_torch = run(conv, coords, features, "torch", upstream)
    raw_spconv, sites_spconv, out_spconv, grads_spconv = run(conv, coords, features, "spconv", upstream)
    if submanifold:  # active sites unchanged, in the input's order
        assert torch.equal(raw_torch, coords) and torch.equal(raw_spconv, coords)
    assert len(sites_torch) > len(coords) // 2 and torch.equal(sites_spconv, sites_torch)
    torch.testing.assert_close(out_spconv, out_torch, rtol=1e-5, atol=1e-5)
    for a, b in zip(grads_spconv, grads_torch):
        assert (a is None) == (b is None)
        if a is not None:
            assert b.abs().sum() > 0
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_weight_layout_is_spconvs_krsc(one_thread):
    """A weight converted by to_spconv_weight, set on spconv's own SubMConv3d module, gives the same output."""
    torch.manual_seed(1)
    coords, features = random_sites(400)
    ours = SparseConv3d(3, 4, (3, 1, 3), submanifold=True)
    theirs = spconv.SubMConv3d(3, 4, (3, 1, 3), padding=(1, 0, 1), bias=False)
    assert theirs.weight.shape == to_spconv_weight(ours.weight).shape == (4, 3, 1, 3, 3)
    with torch.no_grad():
        theirs.weight.copy_(to_spconv_weight(ours.weight))
        expected = ours(SparseTensor(features, coords, SHAPE, 2)).features
        torch.testing.assert_close(theirs(to_spconv_tensor(features, coords, SHAPE, 2)).features, expected)


def test_encoder_state_dict_moves_between_backends(one_thread):
    """In float64: through ten BatchNorm'd layers float32 rounding reaches ~2e-6 of the gradient's scale."""
    grid = CartesianGrid(-2.0, 2.0, -2.0, 2.0, 0.8, 0.8, -2.0, 2.0)  # 5 x 5 BEV over a 40 x 40 x 41 voxel grid
    torch.manual_seed(2)
    on_torch = SparseVoxelEncoder(4, grid, 0.1, STAGES, backend="torch").double()
    on_spconv = SparseVoxelEncoder(4, grid, 0.1, STAGES, backend="spconv").double()
    on_spconv.load_state_dict(on_torch.state_dict())
    g = torch.Generator().manual_seed(3)
    points = torch.rand(3000, 4, generator=g, dtype=torch.float64) * torch.tensor([4.0, 4.0, 4.0, 1.0]) - \
        torch.tensor([2.0, 2.0, 2.0, 0])
    batch = torch.randint(0, 2, (3000,), generator=g)
    outputs = []
    for encoder in (on_torch, on_spconv):
        bev = encoder(points, batch, 2)
        (bev * torch.linspace(-1, 1, bev.numel(), dtype=bev.dtype).view_as(bev)).sum().backward()
        outputs.append((bev.detach(), encoder.conv_input.conv.weight.grad, encoder.state_dict()))
    (bev_t, grad_t, state_t), (bev_s, grad_s, state_s) = outputs
    assert bev_t.shape == (2, on_torch.out_channels, 5, 5) and bev_t.abs().sum() > 0
    torch.testing.assert_close(bev_s, bev_t)
    torch.testing.assert_close(grad_s, grad_t)
    for key in state_t:  # BatchNorm running statistics included
        torch.testing.assert_close(state_s[key], state_t[key])


def test_tiny_detector_with_sparse_voxel_on_spconv_trains(one_thread):
    torch.manual_seed(0)
    config = build_config("ga_hf_c", "kitti360", "tiny")
    config = dataclasses.replace(config, lidar=LidarConfig("sparse_voxel", stages=STAGES, sparse_backend="spconv"))
    model = Detector(config).train()
    assert model.lidar_encoder.backend_for(torch.device("cpu")) == "spconv"
    losses = model(synthetic_batch(config, points=800))
    assert torch.isfinite(losses["total"]) and losses["total"] > 0
    losses["total"].backward()
    weight = model.lidar_encoder.conv_input.conv.weight
    assert weight.grad is not None and weight.grad.abs().sum() > 0


def test_backend_selection():
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert select_backend("auto", cuda) == "spconv" and select_backend("auto", cpu) == "torch"
    assert select_backend("torch", cuda) == "torch" and select_backend("spconv", cpu) == "spconv"
    grid = CartesianGrid(-2.0, 2.0, -2.0, 2.0, 0.8, 0.8, -2.0, 2.0)
    assert SparseVoxelEncoder(4, grid, 0.1, STAGES, backend="torch").backend_for(cuda) == "torch"
    with pytest.raises(ValueError, match=r"^field 'lidar.sparse_backend': unknown sparse backend 'cuda' "):
        check_backend("cuda")


def test_unimportable_spconv_is_a_one_line_error(monkeypatch):
    monkeypatch.setattr(spconv_backend, "spconv_available", lambda: False)
    config = build_config("centerpoint", "kitti360", "full")
    config = dataclasses.replace(config, lidar=dataclasses.replace(config.lidar, sparse_backend="spconv"))
    with pytest.raises(ValueError, match="spconv is requested but not importable") as error:
        Detector(config)
    assert "\n" not in str(error.value)
    assert select_backend("auto", torch.device("cuda")) == "torch"


def test_spconv_on_several_cpu_threads_refuses():
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        coords, features = random_sites(50)
        with pytest.raises(RuntimeError, match=r"needs torch.set_num_threads\(1\)"):
            SparseConv3d(3, 4, 3, submanifold=True)(to_spconv_tensor(features, coords, SHAPE, 2))
    finally:
        torch.set_num_threads(threads)
