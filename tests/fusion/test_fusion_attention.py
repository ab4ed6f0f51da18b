"""CBAM / DA-WCM shapes, the closed form of M_s, suppression on constructed inputs, and the fusion variants."""
import pytest
import torch
import torch.nn.functional as F

from fusion.models.attention import CBAM, ChannelAttention, SpatialAttention
from fusion.models.fusers import CORRECTIONS, CameraLidarFuser, LocalCrossAttention


@pytest.mark.parametrize("spatial_first", [True, False])
@pytest.mark.parametrize("batch_norm", [True, False])
def test_cbam_shapes_and_spatial_map(spatial_first, batch_norm):
    cbam = CBAM(32, spatial_first=spatial_first, batch_norm=batch_norm)
    x = torch.randn(2, 32, 9, 11)
    y = cbam(x)
    assert y.shape == x.shape
    assert cbam.spatial_map.shape == (2, 1, 9, 11)
    assert ((cbam.spatial_map >= 0) & (cbam.spatial_map <= 1)).all()
    assert len(cbam.channel_gate.mlp[0].weight) == 2  # r = 16


def test_cbam_spatial_first_is_the_paper_equation():
    torch.manual_seed(0)
    cbam = CBAM(16, reduction=4, spatial_first=True)
    x = torch.randn(3, 16, 6, 7)
    pooled = torch.cat([x.mean(1, keepdim=True), x.max(1, keepdim=True).values], 1)  # [AvgPool_c; MaxPool_c]
    m_s = torch.sigmoid(F.conv2d(pooled, cbam.spatial_gate.conv.weight, padding=3))
    refined = m_s * x
    mlp = cbam.channel_gate.mlp
    m_c = torch.sigmoid(mlp(refined.mean((2, 3), keepdim=True)) + mlp(refined.amax((2, 3), keepdim=True)))
    torch.testing.assert_close(cbam(x), m_c * refined)
    torch.testing.assert_close(cbam.spatial_map, m_s)


def test_spatial_map_suppresses_constructed_region():
    """Weights set by hand: M_s = sigmoid(5 * mean_c) keeps the cells of positive mean and suppresses the rest."""
    gate = SpatialAttention(7)
    with torch.no_grad():
        gate.conv.weight.zero_()
        gate.conv.weight[0, 0, 3, 3] = 5.0
    x = torch.ones(1, 8, 10, 10)
    x[..., :, 5:] = -1.0
    m_s = gate(x)[0, 0]
    assert (m_s[:, :5] > 0.99).all() and (m_s[:, 5:] < 0.01).all()


def test_dawcm_learns_to_suppress_a_blind_sector():
    """Trained to reproduce features with a noisy sector blanked out, M_s learns to close that sector."""
    torch.manual_seed(0)
    cbam = CBAM(8, reduction=4)
    optimiser = torch.optim.Adam(cbam.parameters(), lr=0.05)
    blind = torch.zeros(16, 16, dtype=torch.bool)
    blind[:, 10:] = True
    for _ in range(150):
        clean = torch.rand(4, 8, 16, 16) + 0.5
        noisy = torch.where(blind, 3.0 * torch.randn(4, 8, 16, 16), clean)
        loss = F.mse_loss(cbam(noisy), torch.where(blind, torch.zeros(()), clean))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    cbam(noisy)
    m_s = cbam.spatial_map[:, 0]
    assert m_s[:, blind].mean() < 0.2 < 0.6 < m_s[:, ~blind].mean()


def test_channel_attention_shape():
    assert ChannelAttention(64).forward(torch.randn(2, 64, 3, 3)).shape == (2, 64, 1, 1)


def test_local_cross_attention_matches_loop():
    torch.manual_seed(0)
    attention = LocalCrossAttention(8, 6, heads=2, window=3).double()
    camera = torch.randn(1, 8, 4, 5, dtype=torch.float64)
    lidar = torch.randn(1, 6, 4, 5, dtype=torch.float64)
    out = attention(camera, lidar)
    q, k, v = attention.query(lidar)[0], attention.key(camera)[0], attention.value(camera)[0]
    expected = torch.zeros(8, 4, 5, dtype=torch.float64)
    for head in range(2):
        channels = slice(4 * head, 4 * head + 4)
        for i in range(4):
            for j in range(5):
                logits, values = [], []
                for di in (-1, 0, 1):
                    for dj in (-1, 0, 1):
                        inside = 0 <= i + di < 4 and 0 <= j + dj < 5
                        key = k[channels, i + di, j + dj] if inside else torch.zeros(4, dtype=torch.float64)
                        value = v[channels, i + di, j + dj] if inside else torch.zeros(4, dtype=torch.float64)
                        logits.append((q[channels, i, j] * key).sum() / 2.0)
                        values.append(value)
                weights = torch.stack(logits).softmax(0)
                expected[channels, i, j] = (weights[:, None] * torch.stack(values)).sum(0)
    expected = camera[0] + attention.out(expected[None])[0]
    torch.testing.assert_close(out[0], expected)


@pytest.mark.parametrize("kind", sorted(CORRECTIONS))
def test_every_fuser_runs_forward_backward(kind):
    fuser = CameraLidarFuser(kind, 16, 24, 32)
    camera = torch.randn(2, 16, 8, 8, requires_grad=True)
    lidar = torch.randn(2, 24, 8, 8, requires_grad=True)
    out = fuser(camera, lidar)
    assert out.shape == (2, 32, 8, 8)
    out.square().mean().backward()
    assert camera.grad.abs().sum() > 0 and lidar.grad.abs().sum() > 0


def test_unknown_fuser_is_rejected():
    with pytest.raises(ValueError, match="unknown fusion"):
        CameraLidarFuser("bogus", 4, 4, 4)
