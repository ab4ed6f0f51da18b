"""convertkit synth: user errors are one line with exit code 2; nothing is left behind."""
from __future__ import annotations

import pytest

from converters.cli import main


def _exit_code(argv):
    try:
        return main(argv)
    except SystemExit as stop:     # argparse usage errors
        return stop.code


@pytest.mark.parametrize("argv, needle", [
    (["synth", "kitti360", "{out}", "--frames", "0", "--seed", "1"], "--frames"),
    (["synth", "kitti360", "{out}", "--frames", "1", "--seed", "1", "--scale", "3"], "--scale"),
    (["synth", "nuscenes", "{out}", "--frames", "1", "--seed", "1"], "invalid choice"),
    (["synth", "kitti360", "{busy}", "--frames", "1", "--seed", "1"], "not empty"),
    (["synth", "dur360bev", "{out}", "--frames", "1", "--seed", "1", "--motion-distortion"], "--motion-distortion"),
])
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, argv, needle):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "file").write_text("x")
    assert _exit_code([a.format(out=tmp_path / "out", busy=busy) for a in argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy"]
