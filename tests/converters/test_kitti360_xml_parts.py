"""One sequence's box XML read in parts by several processes (``--workers``): the same store as one process, and on
a part that does not read, the whole file read again for its own result or message."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from test_converters_reliability import store_snapshot

import converters.kitti360
from converters import kitti360_source
from converters.cli import main as convertkit

SEQUENCE = "2013_05_28_drive_0000_sync"
COMMENT = "<!--\n" + "\n".join(f"<object{i}>" for i in range(400)) + "\n-->\n"


def source_with(replica: Path, root: Path, middle: str = "", cut: int | None = None) -> Path:
    """A copy of the replica whose box XML has ``middle`` inserted between two objects near its middle, or is cut
    after ``cut`` bytes."""
    shutil.copytree(replica, root)
    path = root / "data_3d_bboxes" / "train" / f"{SEQUENCE}.xml"
    text = path.read_text()
    at = text.index("\n<object", len(text) // 2) + 1
    path.write_text(text[:at] + middle + text[at:] if cut is None else text[:cut])
    return path


@pytest.fixture
def small_parts(monkeypatch):
    """Parts of a few kB, so that the test replica's XML is cut into several."""
    monkeypatch.setattr(kitti360_source, "MIN_PART_BYTES", 2000)


@pytest.fixture
def whole_reads(monkeypatch) -> list:
    """The (root, sequence) of every whole-file box read in this process (the parts are read in workers)."""
    reads = []
    read_sequence_boxes = converters.kitti360.read_sequence_boxes
    monkeypatch.setattr(converters.kitti360, "read_sequence_boxes",
                        lambda *args: reads.append(args) or read_sequence_boxes(*args))
    return reads


def test_parts_give_the_store_of_one_process(kitti360_replica, kitti360_store, tmp_path, small_parts, whole_reads):
    root = tmp_path / "source"
    path = source_with(kitti360_replica, root)
    assert len(kitti360_source.bbox_parts(path, 2)) == 2
    assert convertkit(["kitti360", str(root), str(tmp_path / "store"), "--quiet", "--workers", "2"]) == 0
    assert whole_reads == []
    assert store_snapshot(tmp_path / "store") == store_snapshot(kitti360_store)


def test_a_part_that_does_not_read_is_read_whole(kitti360_replica, kitti360_store, tmp_path, small_parts,
                                                 whole_reads):
    """A comment whose lines start with element tags draws a cut inside it; the file itself is valid."""
    root = tmp_path / "source"
    path = source_with(kitti360_replica, root, COMMENT)
    parts = kitti360_source.bbox_parts(path, 2)
    assert path.read_bytes()[parts[1][0]:].startswith(b"<object") and parts[1][0] > path.read_text().index(COMMENT)
    assert convertkit(["kitti360", str(root), str(tmp_path / "store"), "--quiet", "--workers", "2"]) == 0
    assert whole_reads == [(root, SEQUENCE)]
    assert store_snapshot(tmp_path / "store") == store_snapshot(kitti360_store)


def test_a_corrupt_xml_read_in_parts_gives_the_message_of_one_process(kitti360_replica, tmp_path, small_parts,
                                                                     capsys):
    root = tmp_path / "source"
    path = source_with(kitti360_replica, root, cut=(kitti360_replica / "data_3d_bboxes" / "train" /
                                                    f"{SEQUENCE}.xml").stat().st_size * 3 // 4)
    assert len(kitti360_source.bbox_parts(path, 2)) == 2
    messages = []
    for workers in ("1", "2"):
        assert convertkit(["kitti360", str(root), str(tmp_path / workers), "--quiet", "--workers", workers]) == 2
        messages.append(capsys.readouterr().err.strip())
    assert messages[0] == messages[1] and str(path) in messages[0] and "corrupt XML" in messages[0]
    assert len(messages[0].splitlines()) == 1
