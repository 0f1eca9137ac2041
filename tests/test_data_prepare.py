"""``prepare`` on miniature corpora laid out like ../shared/data: unpacking with checksums,
per-corpus folders, the combined folder (links, kept splits, union statistics), re-runs."""

from __future__ import annotations

import hashlib
import io
import json
import tarfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app
from ikmo.data import MotionDataset, prepare
from ikmo.data.stats import mean_std
from ikmo.errors import DataError, MissingResourceError
from ikmo.skeleton import HUMANML3D
from tests.fixtures_data import synth


def _bvh(seed: int, seconds: float = 4.0, fps: float = 30.0, scale: float = 100.0) -> bytes:
    root, local = synth.walk(seconds, fps, seed=seed)
    return synth.bvh_text(root, local, fps, scale=scale).encode()


def _pack(path: Path, members: dict[str, bytes]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(path, "w:xz") as tf:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    (path.parent / "SHA256SUMS").write_text(f"{digest}  {path.name}\n")


@pytest.fixture
def source(tmp_path) -> Path:
    src = tmp_path / "data"
    open_members = {f"cmu-bvh/{k:02d}_01.bvh": _bvh(k) for k in range(1, 9)}
    open_members["cmu-acrnn-bvh/salsa/01.bvh"] = _bvh(20, seconds=6.0, fps=60.0)  # "header" 60, really 30
    _pack(src / "open" / "open-mocap.tar.xz", open_members)
    clips = [{"path": p, "format": "bvh", "frame_time_header": 1 / 30, "fps": 30, "cmu_trial": p[8:13], "description": "walk"}
             for p in open_members if p.startswith("cmu-bvh")]  # fmt: skip
    clips.append({"path": "cmu-acrnn-bvh/salsa/01.bvh", "format": "bvh", "frame_time_header": 1 / 60, "fps": 30,
                  "description": "salsa dance (CMU)", "note": "header says 60 fps, captured at 30"})  # fmt: skip
    (src / "open" / "manifest.json").write_text(json.dumps({"clips": clips}))
    (src / "open" / "ATTRIBUTION.md").write_text("# attribution\n")
    base = "dataset/Bandai-Namco-Research-Motiondataset-2/"
    bandai = {
        base + "cfg/content_label.txt": b"dataset-2_walk\ndataset-2_run",
        base + "cfg/style_label.txt": b"dataset-2_active\ndataset-2_normal",
    }
    for k, (content, style) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1), (0, 0), (1, 1)]):
        name = f"dataset-2_{['walk', 'run'][content]}_{['active', 'normal'][style]}_{k:03d}"
        bandai[base + f"data/{name}.bvh"] = _bvh(100 + k)
        bandai[base + f"data/{name}.json"] = json.dumps({"content": content, "style": style}).encode()
    _pack(src / "bandai2" / "bandai2-bvh.tar.xz", bandai)
    return src


def _split_ids(folder: Path) -> dict[str, set[str]]:
    return {s: set((folder / f"{s}.txt").read_text().split()) for s in ("train", "val", "test")}


def test_prepare_builds_each_corpus_and_the_union(source, tmp_path):
    out = tmp_path / "cache"
    combined = prepare(source, out, progress=False)
    assert combined == out / "open+bandai2"
    open_dir, bandai_dir = out / "open", out / "bandai2"
    for folder in (open_dir, bandai_dir, combined):
        for f in ("Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "all.txt", "convert_report.json", "LICENSE-DATA.md"):
            assert (folder / f).is_file(), (folder, f)
    assert "CC BY-NC 4.0" in (bandai_dir / "LICENSE-DATA.md").read_text()
    assert "CC BY-NC 4.0" in (combined / "LICENSE-DATA.md").read_text()
    assert "CC BY-NC" not in (open_dir / "LICENSE-DATA.md").read_text()
    assert (open_dir / "ATTRIBUTION.md").is_file()
    # The union keeps each corpus's splits and links (not copies) its files.
    for split, ids in _split_ids(combined).items():
        assert ids == _split_ids(open_dir)[split] | _split_ids(bandai_dir)[split]
    ids = (combined / "all.txt").read_text().split()
    assert all(i.startswith(("open_", "Mopen_", "bandai2_", "Mbandai2_")) for i in ids)
    some = next(i for i in ids if i.startswith("bandai2_"))
    assert (combined / "new_joint_vecs" / f"{some}.npy").stat().st_ino == (bandai_dir / "new_joint_vecs" / f"{some}.npy").stat().st_ino
    mean, std, _ = mean_std([np.load(combined / "new_joint_vecs" / f"{i}.npy") for i in ids], HUMANML3D)
    np.testing.assert_allclose(np.load(combined / "Mean.npy"), mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.load(combined / "Std.npy"), std, rtol=1e-5)
    # Metadata: the wrong header rate is corrected, captions come from labels and descriptions.
    report = json.loads((open_dir / "convert_report.json").read_text())
    salsa = next(f for f in report["files"] if "salsa" in f["source"])
    assert salsa["fps_used"] == 30 and salsa["frames_20fps"] == int(6.0 * 60 * 20 / 30) + 1
    assert (bandai_dir / "texts" / "bandai2_walk_active_000_000.txt").read_text().startswith("a person walks forward energetically.")
    assert (open_dir / "texts" / "open_cmu-bvh_01_01_000.txt").read_text().startswith("a person walks.")
    assert MotionDataset(combined, "all", warn=False).skeleton.name == "humanml3d"
    # Open only (the commercial-terms recipe), and a re-run that reuses everything.
    assert prepare(source, out, corpora=("open",), progress=False) == open_dir
    again = json.loads((open_dir / "convert_report.json").read_text())
    assert again["files_cached"] == report["files_converted"] and again["files_converted"] == 0


def test_sample(source, tmp_path):
    path = prepare(source, tmp_path / "c", corpora=("bandai2",), sample=2, progress=False)
    assert path.name == "bandai2-sample2"
    assert json.loads((path / "convert_report.json").read_text())["files_converted"] == 2


def test_bad_sources(source, tmp_path):
    with pytest.raises(DataError, match="unknown corpus nope"):
        prepare(source, tmp_path / "c", corpora=("nope",))
    with pytest.raises(MissingResourceError, match=r"corpora folder .* not found"):
        prepare(tmp_path / "missing", tmp_path / "c")
    (source / "bandai2" / "SHA256SUMS").write_text("0" * 64 + "  bandai2-bvh.tar.xz\n")
    with pytest.raises(DataError, match=r"does not match .*SHA256SUMS.*damaged"):
        prepare(source, tmp_path / "c", corpora=("bandai2",), progress=False)
    (source / "bandai2" / "bandai2-bvh.tar.xz").unlink()
    with pytest.raises(MissingResourceError, match=r"corpus 'bandai2': .*bandai2-bvh\.tar\.xz not found"):
        prepare(source, tmp_path / "c", corpora=("bandai2",), progress=False)


def test_cli_prepare(source, tmp_path):
    res = CliRunner().invoke(app, ["data", "prepare", "--source", str(source), "--out", str(tmp_path / "c"), "--corpus", "open", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "ready:" in res.output and (tmp_path / "c" / "open" / "Mean.npy").is_file()
