"""``fusionkit params`` counts, config files and one-line user errors."""
import pytest
import torch

from fusion.cli import main
from fusion.config import load_config_file
from fusion.configs import build_config
from fusion.models.detector import Detector, count_parameters


def last_line(capsys):
    return capsys.readouterr().out.strip().splitlines()[-1]


@pytest.mark.parametrize("name,paper", [("ga_hf_c", 35.8e6), ("bevfusion", 35.6e6)])
def test_full_parameter_counts_match_the_paper(name, paper, capsys):
    assert main(["params", "--config", name, "--dataset", "kitti360", "--size", "full"]) == 0
    line = last_line(capsys)
    assert line.startswith("parameters: ")
    count = int(line.split()[-1])
    assert abs(count - paper) / paper <= 0.10
    independent = sum(p.numel() for p in Detector(build_config(name, "kitti360", "full")).parameters())
    assert count == independent


def test_resnet50_at_full_width_is_torchvision(capsys):
    import torchvision

    model = Detector(build_config("da_bevdet", "kitti360", "full"))
    reference = torchvision.models.resnet50(weights=None)
    expected = count_parameters(reference) - count_parameters(reference.fc)
    assert count_parameters(model.image_backbone.trunk) == expected


def test_config_file_overrides(tmp_path, capsys):
    path = tmp_path / "run.yaml"
    path.write_text("config: ga_hf_c\ndataset: kitti360\nsize: tiny\ncamera:\n  bev_channels: 24\nfused_channels: 40\n")
    config = load_config_file(path)
    assert config.camera.bev_channels == 24 and config.fused_channels == 40 and config.name == "ga_hf_c"
    assert main(["params", "--config", str(path)]) == 0
    assert int(last_line(capsys).split()[-1]) == count_parameters(Detector(config))


@pytest.mark.parametrize("text,message", [
    ("config: ga_hf_c\ndataset: kitti360\nsize: tiny\ncamera:\n  colour: 3\n", "unknown field 'camera.colour'"),
    ("config: ga_hf_c\ndataset: kitti360\nsize: tiny\nfused_channels: many\n", "field 'fused_channels' must be"),
    ("config: ga_hf_c\ndataset: kitti360\n", "missing field 'size'"),
    ("config: [unclosed\n", "not valid YAML"),
    ("config: ga_hf_c\ndataset: mars\nsize: tiny\n", "unknown dataset"),
    ("config: ga_hf_c\ndataset: kitti360\nsize: tiny\nhead:\n  kind: yolo\n", "field 'head.kind'"),
])
def test_bad_config_file_is_one_line_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["params", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and message in err


def test_bad_arguments_exit_2(capsys):
    assert main(["params", "--config", "ga_hf_x", "--dataset", "kitti360", "--size", "tiny"]) == 2
    assert "unknown config" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["params", "--config", "ga_hf_c", "--dataset", "kitti360", "--size", "huge"])
    assert stop.value.code == 2


def test_local_backbone_weights_are_loaded(tmp_path, capsys):
    config = build_config("da_bevdet", "kitti360", "tiny")
    source = Detector(config).image_backbone.trunk.state_dict()
    weights = tmp_path / "resnet.pt"
    torch.save(source, weights)
    path = tmp_path / "run.yaml"
    path.write_text(f"config: da_bevdet\ndataset: kitti360\nsize: tiny\ncamera:\n  weights: {weights}\n")
    loaded = Detector(load_config_file(path)).image_backbone.trunk.state_dict()
    assert all(torch.equal(loaded[k], source[k]) for k in source)
    missing = tmp_path / "missing.yaml"
    missing.write_text("config: da_bevdet\ndataset: kitti360\nsize: tiny\ncamera:\n  weights: /no/such.pt\n")
    assert main(["params", "--config", str(missing)]) == 2
    assert "camera.weights" in capsys.readouterr().err
