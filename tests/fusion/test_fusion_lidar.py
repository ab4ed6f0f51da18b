"""Voxeliser, pillar scatter and sparse convolution against explicit loops and dense conv3d."""
import math

import pytest
import torch
import torch.nn.functional as F

from fusion.geometry.grids import CartesianGrid
from fusion.models.lidar.pillars import PillarEncoder
from fusion.models.lidar.sparse_voxel import SparseVoxelEncoder
from fusion.ops.sparse_conv import SparseConv3d, SparseTensor
from fusion.ops.voxelize import voxelize

ORIGIN, SIZE, SHAPE = (-4.0, -4.0, -2.0), (0.5, 1.0, 1.0), (4, 8, 16)


def random_cloud(count=400, seed=0):
    g = torch.Generator().manual_seed(seed)
    points = torch.rand(count, 4, generator=g, dtype=torch.float64) * torch.tensor([10, 10, 5, 1.0]) - torch.tensor(
        [5, 5, 2.5, 0.0])
    batch = torch.randint(0, 2, (count,), generator=g)
    return points, batch


def test_voxelize_matches_loop():
    points, batch = random_cloud()
    voxels = voxelize(points, batch, ORIGIN, SIZE, SHAPE)
    groups = {}
    for p, b in zip(points.tolist(), batch.tolist()):
        cell = tuple(math.floor((p[a] - ORIGIN[a]) / SIZE[a]) for a in range(3))
        if all(0 <= c < n for c, n in zip(cell, SHAPE[::-1])):
            groups.setdefault((b, cell[2], cell[1], cell[0]), []).append(p)
    assert 0 < len(groups) < len(points)
    assert sorted(groups) == [tuple(c) for c in voxels.coords.tolist()]  # sorted (batch, z, y, x)
    for row, coord in enumerate(voxels.coords.tolist()):
        expected = torch.tensor(groups[tuple(coord)], dtype=torch.float64)
        assert voxels.counts[row] == len(expected)
        torch.testing.assert_close(voxels.mean[row], expected.mean(0))
    assert (voxels.point_voxel == -1).sum() == len(points) - sum(map(len, groups.values()))


def test_voxelize_cap_is_per_sample():
    points, batch = random_cloud()
    capped = voxelize(points, batch, ORIGIN, SIZE, SHAPE, max_voxels=10, generator=torch.Generator().manual_seed(0))
    assert torch.bincount(capped.coords[:, 0]).tolist() == [10, 10]
    full = voxelize(points, batch, ORIGIN, SIZE, SHAPE)
    kept = capped.point_voxel >= 0
    assert torch.equal(capped.coords[capped.point_voxel[kept]], full.coords[full.point_voxel[kept]])


def test_pillar_scatter_matches_per_pillar_loop():
    grid = CartesianGrid(-4.0, 4.0, -4.0, 4.0, 1.0, 1.0, -2.0, 2.0)
    encoder = PillarEncoder(4, (8,), grid).double().eval()
    points, batch = random_cloud(300, seed=1)
    bev = encoder(points, batch, 2)
    layer = encoder.layers[0]
    for b in range(2):
        for row in range(grid.ny):
            for col in range(grid.nx):
                x0, y0 = grid.x0 + col * grid.dx, grid.y0 + row * grid.dy
                member = (batch == b) & (points[:, 0] >= x0) & (points[:, 0] < x0 + 1) & (points[:, 1] >= y0) & (
                    points[:, 1] < y0 + 1) & (points[:, 2] >= -2) & (points[:, 2] < 2)
                if not member.any():
                    assert (bev[b, :, row, col] == 0).all()
                    continue
                p = points[member]
                centre = torch.tensor([x0 + 0.5, y0 + 0.5], dtype=torch.float64)
                decorated = torch.cat([p, p[:, :3] - p[:, :3].mean(0), p[:, :2] - centre], 1)
                expected = torch.relu(layer.norm(layer.linear(decorated))).max(0).values
                torch.testing.assert_close(bev[b, :, row, col], expected)


def dense_reference(conv: SparseConv3d, x: SparseTensor) -> torch.Tensor:
    weight = conv.weight.permute(4, 3, 0, 1, 2)  # [out, in, kz, ky, kx]
    return F.conv3d(x.dense(), weight, stride=conv.stride, padding=conv.padding)


@pytest.mark.parametrize("stride,padding,kernel", [(1, 1, 3), (2, 1, 3), (2, (0, 1, 1), 3), ((2, 1, 1), 0, (3, 1, 1))])
def test_sparse_conv_matches_dense_conv3d(stride, padding, kernel):
    torch.manual_seed(0)
    shape = (7, 9, 10)
    coords = torch.unique(torch.stack([torch.randint(0, 2, (60,)), torch.randint(0, 7, (60,)),
                                       torch.randint(0, 9, (60,)), torch.randint(0, 10, (60,))], 1), dim=0)
    x = SparseTensor(torch.randn(len(coords), 3, dtype=torch.float64), coords, shape, 2)
    conv = SparseConv3d(3, 4, kernel, stride, padding).double()
    out = conv(x)
    dense = dense_reference(conv, x)
    assert out.shape == tuple(dense.shape[2:])
    torch.testing.assert_close(out.dense(), dense)  # values at every site; inactive sites are 0 in both
    occupancy = F.conv3d((x.dense().abs().sum(1, keepdim=True) > 0).double(),
                         torch.ones(1, 1, *conv.kernel_size, dtype=torch.float64), stride=conv.stride,
                         padding=conv.padding)
    assert len(out.coords) == int((occupancy > 0).sum())  # exactly the sites an input reaches


def test_submanifold_conv_keeps_sites_and_matches_dense_at_them():
    torch.manual_seed(1)
    coords = torch.unique(torch.stack([torch.zeros(40, dtype=torch.long), torch.randint(0, 5, (40,)),
                                       torch.randint(0, 6, (40,)), torch.randint(0, 6, (40,))], 1), dim=0)
    x = SparseTensor(torch.randn(len(coords), 2, dtype=torch.float64, requires_grad=True), coords, (5, 6, 6), 1)
    conv = SparseConv3d(2, 3, 3, submanifold=True).double()
    out = conv(x)
    assert torch.equal(out.coords, coords)
    dense = dense_reference(conv, x)
    b, z, y, xx = coords.unbind(1)
    torch.testing.assert_close(out.features, dense[b, :, z, y, xx])
    assert torch.autograd.gradcheck(lambda f: conv(SparseTensor(f, coords, (5, 6, 6), 1)).features, (x.features,))


def test_sparse_voxel_encoder_bev_contract():
    grid = CartesianGrid(-3.2, 3.2, -3.2, 3.2, 0.8, 0.8, -2.0, 2.0)
    encoder = SparseVoxelEncoder(4, grid, voxel_z=0.1, stages=((4, 8), (8, 8), (8, 8), (8,)))
    points, batch = random_cloud(500, seed=2)
    bev = encoder(points.float() * 0.6, batch, 2)
    assert bev.shape == (2, encoder.out_channels, *grid.shape)
    assert encoder.out_channels == 8 * 2  # 41 z layers -> 21 -> 11 -> 5 -> 2
    assert bev.abs().sum() > 0
    bev.mean().backward()
    assert encoder.conv_input.conv.weight.grad.abs().sum() > 0


def test_sparse_voxel_encoder_rejects_a_grid_that_loses_z():
    grid = CartesianGrid(-3.2, 3.2, -3.2, 3.2, 0.8, 0.8, -2.0, 2.0)
    with pytest.raises(ValueError, match="voxel_z"):
        SparseVoxelEncoder(4, grid, voxel_z=0.4)
