"""The report and the merged tables: totals in ``conversion_report.json`` equal counts taken from the written tables;
every table is canonical JSON; a damaged scene fragment stops the merge with one line naming it."""
from __future__ import annotations

import json
import shutil
from collections import Counter

import pytest

from converters.cli import main as convertkit

VERSIONS = {"kitti360": "v1.0-kitti360", "fisheye3dod": "v1.0-fisheye3dod", "dur360bev": "v1.0-dur360bev"}


@pytest.mark.parametrize("dataset", VERSIONS)
def test_report_counts_equal_the_tables(dataset, request):
    store = request.getfixturevalue(f"{dataset}_store")
    texts = {p.stem: p.read_text() for p in (store / VERSIONS[dataset]).glob("*.json")}
    tables = {name: json.loads(text) for name, text in texts.items()}
    for name, text in texts.items():
        assert text == json.dumps(tables[name], sort_keys=True) + "\n", name
    report = json.loads((store / "conversion_report.json").read_text())
    categories = {c["token"]: c["name"] for c in tables["category"]}
    instance_class = {i["token"]: categories[i["category_token"]] for i in tables["instance"]}
    boxes = Counter(instance_class[a["instance_token"]] for a in tables["sample_annotation"])
    assert report["tables"] == {name: len(rows) for name, rows in tables.items() if name != "splits"}
    assert (report["scenes"], report["samples"]) == (len(tables["scene"]), len(tables["sample"]))
    assert report["boxes_per_class"] == {name: boxes.get(name, 0) for name in sorted(categories.values())}
    assert sum(boxes.values()) > 0
    assert report["cameras"] == sorted(s["channel"] for s in tables["sensor"] if s["modality"] == "camera")


def test_damaged_fragment_stops_the_merge(kitti360_replica, kitti360_store, tmp_path, capsys):
    out = tmp_path / "store"
    shutil.copytree(kitti360_store, out, symlinks=True)
    shutil.rmtree(out / VERSIONS["kitti360"])
    fragment = sorted((out / ".fragments").glob("*.json"))[0]
    lines = fragment.read_text().split("\n")
    fragment.write_text("\n".join([lines[0], *lines[2:]]))     # a table line lost
    assert convertkit(["kitti360", str(kitti360_replica), str(out), "--quiet", "--resume"]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and str(fragment) in message and "unreadable scene fragment" in message
    assert not (out / VERSIONS["kitti360"]).exists()
