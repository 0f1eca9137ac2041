"""A Bandai-style folder whose labels we partly do not know converts completely: unknown labels
and missing label files fall back to captions from the file name and label text, warned once per
kind and listed in ``convert_report.json``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ikmo.data import ConvertConfig, convert
from ikmo.data.captions import label_caption
from tests.test_data_prepare import _bvh


def test_label_captions_read_like_the_others() -> None:
    assert label_caption("dataset-2_jump-high_proud_003", "jump-high", "proud") == "a person does jump high in a proud style."
    assert label_caption("dataset-2_jump-high_active_003", "jump-high", "active") == "a person does jump high energetically."
    assert label_caption("spin_kick_12", None, None) == "a person does spin kick."


@pytest.fixture
def bandai_folder(tmp_path: Path) -> Path:
    root = tmp_path / "Bandai-Namco-Research-Motiondataset-2"
    (root / "cfg").mkdir(parents=True)
    (root / "data").mkdir()
    (root / "cfg" / "content_label.txt").write_text("dataset-2_walk\ndataset-2_run\ndataset-2_jump-high\n")
    (root / "cfg" / "style_label.txt").write_text("dataset-2_active\ndataset-2_normal\n")
    takes = {
        "dataset-2_walk_active_001": {"content": 0, "style": 0},  # known
        "dataset-2_jump-high_active_002": {"content": 2, "style": 0},  # a content label outside our vocabulary
        "dataset-2_jump-high_proud_003": {"content": 2, "style": 7},  # a style index outside the label file
        "take_004": None,  # no label file, no label in the name
    }
    for k, (name, label) in enumerate(takes.items()):
        (root / "data" / f"{name}.bvh").write_bytes(_bvh(200 + k))
        if label is not None:
            (root / "data" / f"{name}.json").write_text(json.dumps(label))
    return root


def test_unknown_and_missing_labels_do_not_stop_a_conversion(bandai_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    report = convert(bandai_folder / "data", out, config=ConvertConfig(mirror=False), progress=False)
    doc = json.loads((out / "convert_report.json").read_text())
    files = {Path(f["source"]).stem: f for f in doc["files"]}
    assert all(f["status"] == "converted" for f in files.values()), [(k, f["reason"]) for k, f in files.items()]
    assert files["dataset-2_walk_active_001"]["clips"][0]["captions"][0] == "a person walks forward energetically."
    assert not any("caption fallback" in n for n in files["dataset-2_walk_active_001"]["notes"])
    caps = {k: f["clips"][0]["captions"] for k, f in files.items()}
    assert caps["dataset-2_jump-high_active_002"] == ["a person does jump high energetically."]
    assert caps["dataset-2_jump-high_proud_003"] == ["a person does jump high."]
    assert caps["take_004"] == ["a person does take."]
    for name in ("dataset-2_jump-high_active_002", "dataset-2_jump-high_proud_003", "take_004"):
        assert any(n.startswith("caption fallback: ") for n in files[name]["notes"]), name
    warned = [w for w in doc["warnings"] if "captioned from their file name" in w]
    assert len(warned) == 3 and any("unknown Bandai label 'jump-high'" in w for w in warned)  # one per kind
    assert report.warnings == doc["warnings"]
