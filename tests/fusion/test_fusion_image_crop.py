"""Pre-cropped stores (``convertkit ... --images crop WxH``): the reader builds rays on the source image's calibration,
offset by the recorded window, and the pixels it feeds the network are those of the same source region."""
import json
import shutil

import cv2
import numpy as np
import pytest
import torch

from fusion.configs import build_config
from fusion.data.dataset import StoreDataset, band_crop
from fusion.data.store import StoreError, calibkit_camera
from fusion_store import write_store

SIZE = (700, 700)


def crop_store(root, window):
    """Cut every camera image of the store at ``root`` to ``window`` and record it as the converters do."""
    version = root / "v1.0-toy"
    calibrated = json.loads((version / "calibrated_sensor.json").read_text())
    for record in calibrated:
        if "camera_model" in record:
            record["camera_model"]["image_crop"] = {"source_size": list(SIZE), "window": list(window)}
    (version / "calibrated_sensor.json").write_text(json.dumps(calibrated))
    data = json.loads((version / "sample_data.json").read_text())
    x0, y0, w, h = window
    for record in data:
        if record["fileformat"] == "jpg":
            path = root / record["filename"]
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            path.write_bytes(cv2.imencode(".png", image[y0:y0 + h, x0:x0 + w])[1].tobytes())
            record["width"], record["height"] = w, h
    (version / "sample_data.json").write_text(json.dumps(data))


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    full = tmp_path_factory.mktemp("full")
    write_store(full, image_size=SIZE)
    window = (60, 180, 560, 320)
    cropped = tmp_path_factory.mktemp("cropped")
    write_store(cropped, image_size=SIZE)
    for name in ("CAM_LEFT", "CAM_RIGHT"):  # the same random images as the full store: the generator is seeded
        for path in (full / "samples" / name).iterdir():
            assert (cropped / "samples" / name / path.name).read_bytes() == path.read_bytes()
    crop_store(cropped, window)
    return full, cropped, window


def test_cropped_store_reads_the_same_source_region(stores):
    full, cropped, window = stores
    config = build_config("ga_hf_c", "kitti360", "small")
    reader = StoreDataset(cropped, "toy_all", config)
    sample = reader.load(0, seed=0)
    frame = StoreDataset(full, "toy_all", config).index.frame(reader.tokens[0])
    in_w, in_h = config.camera.input_size
    bx, by, bw, bh = band_crop(window[2], window[3], config.camera.input_size, 0.5)
    x0, y0 = window[0] + bx, window[1] + by  # the band in source-image pixels
    for n, record in enumerate(frame.cameras[:2]):
        source = cv2.imread(str(record.filename), cv2.IMREAD_COLOR)
        expected = cv2.resize(source[y0:y0 + bh, x0:x0 + bw], (in_w, in_h), interpolation=cv2.INTER_AREA)
        expected = torch.from_numpy(cv2.cvtColor(expected, cv2.COLOR_BGR2RGB).astype(np.float32) / 255).permute(2, 0, 1)
        torch.testing.assert_close(sample.images[n], expected)
        # each feature pixel's ray: the full-image camera unprojecting its centre in source pixels
        camera = calibkit_camera(record.camera_model, record.channel)
        cols, rows = np.meshgrid(np.arange(in_w // 16), np.arange(in_h // 16))
        u = x0 + (cols + 0.5) * bw / (in_w // 16) - 0.5
        v = y0 + (rows + 0.5) * bh / (in_h // 16) - 0.5
        rays, valid = camera.unproject(np.stack([u, v], -1).astype(np.float64))
        np.testing.assert_allclose(sample.rays[n].numpy(), np.asarray(rays), atol=1e-5)
        assert torch.equal(sample.ray_valid[n], torch.from_numpy(np.asarray(valid)))


def test_window_filling_the_band_reproduces_the_uncropped_reader(tmp_path):
    write_store(tmp_path / "full", image_size=SIZE)
    write_store(tmp_path / "cropped", image_size=SIZE)
    config = build_config("dap_bevdet", "kitti360", "small")
    crop_store(tmp_path / "cropped", band_crop(*SIZE, config.camera.input_size, 0.5))
    plain = StoreDataset(tmp_path / "full", "toy_all", config).load(2, seed=0)
    cropped = StoreDataset(tmp_path / "cropped", "toy_all", config).load(2, seed=0)
    torch.testing.assert_close(cropped.images, plain.images)
    torch.testing.assert_close(cropped.rays, plain.rays)


def test_image_not_matching_its_window_is_an_error(stores):
    _, cropped, _ = stores
    bad = cropped.parent / "bad"
    shutil.copytree(cropped, bad)
    calibrated = json.loads((bad / "v1.0-toy" / "calibrated_sensor.json").read_text())
    for record in calibrated:
        if "camera_model" in record:
            record["camera_model"]["image_crop"]["window"] = [0, 0, 600, 320]
    (bad / "v1.0-toy" / "calibrated_sensor.json").write_text(json.dumps(calibrated))
    reader = StoreDataset(bad, "toy_all", build_config("ga_hf_c", "kitti360", "small"))
    with pytest.raises(StoreError, match="image_crop window is 600x320"):
        reader.load(0, seed=0)
    calibrated[1]["camera_model"]["image_crop"]["window"] = [200, 0, 600, 320]
    (bad / "v1.0-toy" / "calibrated_sensor.json").write_text(json.dumps(calibrated))
    with pytest.raises(StoreError, match="does not fit the source size"):
        StoreDataset(bad, "toy_all", build_config("ga_hf_c", "kitti360", "small")).load(0, seed=0)
