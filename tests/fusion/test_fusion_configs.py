"""Every named config builds and runs forward / backward / decode at tiny size, on every dataset."""
import math

import pytest
import torch

from fusion.configs import DATASETS, VARIANTS, build_config
from fusion.models.detector import Detector
from fusion_testing import synthetic_batch


@pytest.mark.parametrize("dataset", list(DATASETS))
@pytest.mark.parametrize("name", list(VARIANTS))
def test_tiny_config_forward_backward(name, dataset):
    torch.manual_seed(0)
    config = build_config(name, dataset, "tiny")
    model = Detector(config).train()
    batch = synthetic_batch(config)
    losses = model(batch)
    assert set(losses) >= {"box", "total"} and set(losses) & {"heatmap", "class"}
    assert all(torch.isfinite(v) for v in losses.values()) and losses["total"] > 0
    losses["total"].backward()
    for part_name, part in model.named_children():  # every stage receives gradient
        parameters = list(part.parameters())
        assert not parameters or any(p.grad is not None and p.grad.abs().sum() > 0 for p in parameters), part_name
    if model.image_backbone is not None:
        assert model.image_backbone.trunk.conv1.weight.grad.abs().sum() > 0  # through the splat to the images
    model.eval()
    predictions = model(batch)
    assert len(predictions) == 2
    for prediction in predictions:
        k = len(prediction["scores"])
        assert prediction["boxes"].shape == (k, 9) and prediction["labels"].shape == (k,)
        assert (prediction["labels"] < len(config.class_names)).all()
    if config.fusion == "da_wcm":
        assert model.spatial_attention().shape == (2, 1, *config.bev.grid().shape)
    else:
        assert model.spatial_attention() is None


def test_variants_differ_where_the_paper_says():
    ga_hf = build_config("ga_hf_c", "kitti360", "full")
    assert ga_hf.camera.grid == "polar" and ga_hf.camera.ray_model == "true" and ga_hf.fusion == "da_wcm"
    assert ga_hf.camera.input_size == (704, 256) and ga_hf.lidar.encoder == "sparse_voxel"
    assert build_config("bevdet", "kitti360", "full").camera.ray_model == "pinhole"
    assert build_config("da_bevdet", "kitti360", "full").camera.grid == "cartesian"
    assert build_config("dap_bevdet", "kitti360", "full").camera.decode_in_polar
    assert build_config("bevfusion", "kitti360", "full").fusion == "concat"
    assert build_config("ga_hf_t", "kitti360", "full").head.kind == "transfusion"
    assert build_config("ga_hf_c", "dur360bev", "full").camera.input_size == (640, 320)
    assert build_config("ga_hf_c", "fisheye3dod", "full").camera.input_size == (800, 384)
    tiny = build_config("ga_hf_c", "kitti360", "tiny")
    assert tiny.camera.polar_rho_max >= tiny.bev.half_range * math.sqrt(2)  # polar grid covers the corners


def test_unknown_names_are_rejected():
    with pytest.raises(ValueError, match="unknown config"):
        build_config("nope", "kitti360", "tiny")
    with pytest.raises(ValueError, match="unknown dataset"):
        build_config("ga_hf_c", "nuscenes", "tiny")


def test_polar_decoder_is_equivariant_to_azimuth_rolls():
    """DAP-BEVDet decodes in polar space with circular azimuth padding: rolling the polar BEV by k sectors (a
    multiple of the decoder's stride 2) rolls the decoded polar features by k sectors exactly (no seam)."""
    torch.manual_seed(0)
    model = Detector(build_config("dap_bevdet", "kitti360", "tiny")).eval()
    polar = torch.randn(1, model.config.camera.bev_channels, *model.view_transform.grid.shape)
    pad = model.azimuth_pad

    def decode(x):
        x = torch.cat([x[..., -pad:], x, x[..., :pad]], dim=-1)
        return model.neck(model.decoder(x))[..., pad:-pad]

    with torch.no_grad():
        base = decode(polar)
        for k in (2, 6, 16):
            torch.testing.assert_close(decode(torch.roll(polar, k, dims=-1)), torch.roll(base, k, dims=-1))
        unwrapped = model.neck(model.decoder(torch.roll(polar, 2, dims=-1)))  # zero padding at the seam instead
        assert not torch.allclose(unwrapped, torch.roll(model.neck(model.decoder(polar)), 2, dims=-1), atol=1e-4)
        # and the detector uses exactly this path before the warp
        model.camera_bev = lambda batch: polar
        torch.testing.assert_close(model.bev_features(None), model.warp(base))


@pytest.mark.parametrize("dataset", ["kitti360", "dur360bev", "fisheye3dod"])
def test_small_grid_covers_the_evaluated_car_range(dataset):
    from eval.api import resolve_config

    config = build_config("ga_hf_c", dataset, "small")
    car = {"kitti360": "car", "dur360bev": "car", "fisheye3dod": "Car"}[dataset]
    assert config.bev.half_range >= resolve_config(dataset).class_range[car]  # every evaluated car can be found
    grid = config.bev.grid()
    assert grid.nx == grid.ny == 64  # a CPU-sized grid
    assert config.camera.polar_rho_max >= config.bev.half_range * 2 ** 0.5  # the polar grid reaches its corners
