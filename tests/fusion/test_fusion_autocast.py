"""Mixed precision (the AMP path of CUDA training) exercised on the CPU with bfloat16 autocast: every config and the
sparse voxel encoder run forward / backward / decode with geometry kept in float32."""
import pytest
import torch

from fusion.configs import VARIANTS, build_config
from fusion.geometry.grids import CartesianGrid
from fusion.models.detector import Detector
from fusion.models.lidar.sparse_voxel import SparseVoxelEncoder
from fusion_testing import synthetic_batch


@pytest.mark.parametrize("name", list(VARIANTS))
def test_tiny_configs_under_autocast(name):
    torch.manual_seed(0)
    config = build_config(name, "kitti360", "tiny")
    model = Detector(config).train()
    batch = synthetic_batch(config)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        losses = model(batch)
    assert torch.isfinite(losses["total"])
    losses["total"].backward()
    model.eval()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        predictions = model(batch)
    assert len(predictions) == 2


def test_sparse_voxel_encoder_under_autocast():
    grid = CartesianGrid(-3.2, 3.2, -3.2, 3.2, 0.8, 0.8, -2.0, 2.0)
    encoder = SparseVoxelEncoder(4, grid, voxel_z=0.1, stages=((4, 8), (8, 8), (8, 8), (8,)))
    g = torch.Generator().manual_seed(0)
    points = torch.rand(500, 4, generator=g) * torch.tensor([6.0, 6.0, 3.0, 1.0]) - torch.tensor([3.0, 3.0, 1.5, 0.0])
    with torch.autocast("cpu", dtype=torch.bfloat16):
        bev = encoder(points, torch.zeros(500, dtype=torch.long), 1)
    bev.float().mean().backward()
    assert encoder.conv_input.conv.weight.grad.abs().sum() > 0
