"""``converters.synthesize / convert / validate_store / write_infos``: the same files as the ``convertkit`` commands, results
returned, and bad input raised as the commands' one-line error."""
import json

import pytest

import converters
from calibkit.cli_support import UserError
from converters.cli import main as convertkit


def test_the_api_writes_what_the_commands_write(tmp_path):
    replica = converters.synthesize("fisheye3dod", tmp_path / "replica", frames=2, seed=4, scale=0.2, progress=False)
    assert convertkit(["synth", "fisheye3dod", str(tmp_path / "replica-cli"), "--frames", "2", "--seed", "4",
                       "--scale", "0.2", "--quiet"]) == 0
    ours = sorted(p.relative_to(replica) for p in replica.rglob("*") if p.is_file())
    assert ours == sorted(p.relative_to(tmp_path / "replica-cli") for p in (tmp_path / "replica-cli").rglob("*")
                          if p.is_file())
    for path in ours:
        assert (replica / path).read_bytes() == (tmp_path / "replica-cli" / path).read_bytes(), path
    result = converters.convert("fisheye3dod", replica, tmp_path / "store", images="copy", progress=False)
    assert result.store == tmp_path / "store" and result.version == "v1.0-fisheye3dod"
    assert result.report == json.loads((tmp_path / "store" / "conversion_report.json").read_text())
    assert converters.validate_store(result.store) == []
    assert convertkit(["check", str(result.store)]) == 0
    infos = converters.write_infos(result.store, "mmdet3d", out=tmp_path / "infos")
    assert sorted(infos) == ["fisheye3dod_train", "fisheye3dod_val"]
    assert all(path.is_file() and path.parent == tmp_path / "infos" for path in infos.values())


def test_bad_input_raises_the_commands_one_line_error(tmp_path, capsys):
    with pytest.raises(UserError, match=r"--images: expected link, copy or crop WxH, got 'crop'"):
        converters.convert("kitti360", tmp_path, tmp_path / "out", images="crop")
    assert convertkit(["kitti360", str(tmp_path), str(tmp_path / "out"), "--images", "crop"]) == 2
    assert "--images: expected link, copy or crop WxH, got 'crop'" in capsys.readouterr().err
    with pytest.raises(UserError, match="--calibration: only for dur360bev"):
        converters.convert("kitti360", tmp_path, tmp_path / "out", calibration=tmp_path / "calib.json")
    with pytest.raises(UserError, match="--frames: expected 1..100000, got 0"):
        converters.synthesize("kitti360", tmp_path / "replica", frames=0, seed=0)
    with pytest.raises(UserError, match="--format: expected one of mmdet3d, mmdet3d-v0"):
        converters.write_infos(tmp_path, "openpcdet")
