"""The background writer: every queued write is done on leaving the block, and a failed write is not lost."""
from __future__ import annotations

import numpy as np
import pytest

from converters.background import BackgroundWriter
from converters.synth.output import write_bytes, write_png


def test_all_writes_are_done_on_leaving_the_block(tmp_path):
    image = np.random.default_rng(0).integers(0, 256, (64, 48, 3), dtype=np.uint8)
    with BackgroundWriter(backlog=2) as background:
        for index in range(20):
            background.submit(write_png, tmp_path / "images" / f"{index:02d}.png", image)
            background.submit(write_bytes, tmp_path / "raw" / f"{index:02d}.bin", bytes([index]) * 3)
    assert sorted(p.name for p in (tmp_path / "images").iterdir()) == [f"{i:02d}.png" for i in range(20)]
    assert all((tmp_path / "raw" / f"{i:02d}.bin").read_bytes() == bytes([i]) * 3 for i in range(20))


def test_a_failed_write_is_raised(tmp_path):
    (tmp_path / "blocker").write_text("a file where a folder is needed")
    with pytest.raises(OSError):
        with BackgroundWriter() as background:
            background.submit(write_bytes, tmp_path / "blocker" / "scan.bin", b"\0")
