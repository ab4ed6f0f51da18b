"""``convertkit render``: one sample drawn through the true lens models, and bad input in one line."""
import json

import cv2

from converters.cli import main as convertkit

VERSION = "v1.0-kitti360"


def test_render_draws_every_camera_and_the_bev(kitti360_store, tmp_path, capsys):
    token = json.loads((kitti360_store / VERSION / "sample.json").read_text())[0]["token"]
    out = tmp_path / "sample.png"
    assert convertkit(["render", str(kitti360_store), "--sample", token, "--out", str(out)]) == 0
    assert f"sample {token}" in capsys.readouterr().out
    image = cv2.imread(str(out))
    height, width = image.shape[:2]
    assert width > 2.5 * height  # two camera panels and the BEV side by side
    assert image.std() > 20


def test_unknown_sample_is_one_line_exit_2(kitti360_store, tmp_path, capsys):
    assert convertkit(["render", str(kitti360_store), "--sample", "nope", "--out", str(tmp_path / "x.png")]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "'nope'" in message and "sample.json" in message
    assert not (tmp_path / "x.png").exists()
