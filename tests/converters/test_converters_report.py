"""The report and the merged tables: totals in ``conversion_report.json`` equal counts taken from the written tables;
every table is canonical JSON; a damaged scene fragment stops the merge with one line naming it."""
from __future__ import annotations

import json
import shutil
from collections import Counter

import pytest

from converters.cli import main as convertkit
from converters.nuscenes_store import dumps

VERSIONS = {"kitti360": "v1.0-kitti360", "fisheye3dod": "v1.0-fisheye3dod", "dur360bev": "v1.0-dur360bev"}


def keys_sorted(value) -> bool:
    """Every object in the parsed JSON ``value`` has its keys in sorted order."""
    if isinstance(value, dict):
        return list(value) == sorted(value) and all(keys_sorted(v) for v in value.values())
    return all(keys_sorted(v) for v in value) if isinstance(value, list) else True


@pytest.mark.parametrize("dataset", VERSIONS)
def test_report_counts_equal_the_tables(dataset, request):
    store = request.getfixturevalue(f"{dataset}_store")
    texts = {p.stem: p.read_text() for p in (store / VERSIONS[dataset]).glob("*.json")}
    tables = {name: json.loads(text) for name, text in texts.items()}
    for name, text in texts.items():       # canonical: re-encoding the parsed table gives the same bytes
        assert text == dumps(tables[name]) and keys_sorted(tables[name]), name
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


def test_canonical_json_rejects_non_finite_numbers():
    for value in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError):
            dumps([{"translation": [0.0, value, 1.0]}])
    assert dumps([{"b": None, "a": [1e-07, "é"]}]) == '[{"a":[1e-07,"é"],"b":null}]\n'
    assert json.loads(dumps({"z": 0.1, "a": 1e-05})) == {"a": 1e-05, "z": 0.1}
