"""The GPU recipe: the pack (`ikmo data pack`), the torch-only path, and `scripts/train_gpu.sh
--dry-run`, which checks the device's limits (files that travel, files that come back)."""

from __future__ import annotations

import os
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from ikmo.data.dataset import MotionDataset
from ikmo.data.pack import MIB, read_pack, write_pack
from ikmo.errors import DataError
from ikmo.train import load_train_config, train
from ikmo.train.config import ConfigError
from ikmo.train.gpu import check_inputs, check_outputs
from tests.model_fixtures import make_dataset

REPO = Path(__file__).resolve().parents[1]


class HashEncoder:
    """A deterministic stand-in for MiniLM (the pack stores whatever the encoder gives)."""

    name, dim = "minilm", 384

    def encode(self, texts: list[str]) -> torch.Tensor:
        return torch.stack([torch.from_numpy(np.random.default_rng(zlib.crc32(t.encode())).standard_normal(384)).float() for t in texts])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("ds"), n=16, frames=48)


@pytest.fixture(scope="module")
def pack(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("pack") / "pack.safetensors"
    write_pack(MotionDataset(dataset, "train", warn=False), out, HashEncoder())
    return out


def test_a_pack_reads_back_as_the_dataset(dataset, pack) -> None:
    ds = MotionDataset(dataset, "train", warn=False)
    packed = MotionDataset.from_pack(pack)
    assert packed.ids == ds.ids and len(packed) == len(ds)
    for i in range(len(ds)):
        assert packed.captions(i) == ds.captions(i)
        expected = ds.normalise(ds.raw_motion(i)).astype(np.float16).astype(np.float32) * ds.std + ds.mean
        np.testing.assert_array_equal(packed.raw_motion(i), expected)  # float16 of the normalised features, exactly
    enc = HashEncoder()
    for text, emb in packed.text_embeddings.items():
        torch.testing.assert_close(emb, enc.encode([text])[0].half().float())
    assert packed.skeleton.name == "humanml3d" and packed.text_encoder == "minilm"


def test_a_pack_keeps_to_its_size_cap_and_spreads_over_captions(dataset, tmp_path) -> None:
    ds = MotionDataset(dataset, "train", warn=False)
    per_clip = len(ds.raw_motion(0)) * 263 * 2
    report = write_pack(ds, tmp_path / "small.safetensors", HashEncoder(), max_mib=(4.5 * per_clip + 8000) / MIB)
    assert report.bytes <= (4.5 * per_clip + 8000) and 2 <= report.clips < len(ds)
    small = MotionDataset.from_pack(report.path)
    firsts = {small.captions(i)[0] for i in range(len(small))}
    assert len(firsts) == min(report.clips, 4)  # one clip of each caption before a second of any
    with pytest.raises(DataError, match="fits"):
        write_pack(ds, tmp_path / "none.safetensors", HashEncoder(), max_mib=0.001)


def test_bad_pack_files_give_clear_errors(tmp_path) -> None:
    with pytest.raises(DataError, match="no such pack"):
        read_pack(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a pack")
    with pytest.raises(DataError, match="not a readable"):
        read_pack(tmp_path / "junk.safetensors")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "other.safetensors"), metadata={"format": "something"})
    with pytest.raises(DataError, match="expected 'ikmo-pack-1'"):
        read_pack(tmp_path / "other.safetensors")


def test_training_from_a_pack_needs_no_text_encoder(pack, tmp_path, monkeypatch) -> None:
    """The device has no MiniLM weights: a run on a pack reads the captions' embeddings from it."""
    import math

    import ikmo.train.loop as loop

    def no_encoder(*_a, **_k):
        raise AssertionError("a run on a pack loaded the text encoder")

    monkeypatch.setattr(loop, "load_text_encoder", no_encoder)
    cfg = dict(task="base", preset="tiny", steps=3, batch_size=4, num_workers=0, save_every=3, log_every=1, warmup=1)
    result = train(load_train_config(None, data=str(pack), out=str(tmp_path / "a"), **cfg), progress=False)
    assert result.final.is_dir() and math.isfinite(result.last_loss)
    with pytest.raises(ConfigError, match="diagnostics"):
        train(load_train_config(None, data=str(pack), out=str(tmp_path / "b"), diagnostics=True, **cfg), progress=False)


def test_the_limits_are_checked(tmp_path) -> None:
    out = tmp_path / "OUT"
    (out / "a" / "b" / "c").mkdir(parents=True)
    (out / "a" / "b" / "c" / "deep.txt").write_text("x")
    (out / "bad name.txt").write_text("x")
    with open(out / "big.bin", "wb") as f:
        f.truncate(17 * MIB)
    for i in range(7):
        (out / f"f{i}").write_text("x")
    problems = "\n".join(check_outputs(out))
    assert "10 files" in problems and "big.bin: 17.0 MiB" in problems
    assert "deep.txt: more than 2 folders" in problems and "bad name.txt: only letters" in problems
    huge = tmp_path / "huge.safetensors"
    with open(huge, "wb") as f:
        f.truncate(31 * MIB)
    report = check_inputs(huge, REPO)
    assert any("over the pack's 30 MiB" in p for p in report.problems)
    with open(huge, "wb") as f:
        f.truncate(40 * MIB)
    assert any("working tree that travels" in p for p in check_inputs(huge, REPO).problems)


def test_the_skeleton_tables_bundled_for_torch_only_installs_are_the_rust_ones() -> None:
    import json

    from ikmo.kinematics import _rust
    from ikmo.paths import assets_dir

    def plain(v):  # numpy arrays and tuples as the JSON lists they were written as
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return v

    bundled = json.loads((assets_dir() / "skeletons.json").read_text())
    for name in ("humanml3d", "kit"):
        rust = {k: plain(v) for k, v in _rust.skeleton_table(name).items()}
        assert bundled[name] == rust, name


def test_the_dry_run_passes_on_the_torch_only_path(pack, tmp_path) -> None:
    """What CI runs: the script itself, the Rust extension switched off as on the device, the
    shipped base and a small pack; a few CPU steps, then the files for $OUT checked."""
    env = {**os.environ, "OMP_NUM_THREADS": "2"}
    env.pop("IKMO_NO_RUST", None)
    done = subprocess.run(["bash", str(REPO / "scripts" / "train_gpu.sh"), "--dry-run", "--quiet", "--pack", str(pack)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "dry run: within the device's limits" in done.stdout
    assert "$OUT/weights/model.safetensors" in done.stdout and "working tree that travels" in done.stdout
    probe = subprocess.run([sys.executable, "-c", "from ikmo import kinematics; print(kinematics.backend())"],
                           env={**env, "IKMO_NO_RUST": "1"}, capture_output=True, text=True, check=True)  # fmt: skip
    assert probe.stdout.strip() == "torch"


def test_the_packed_corpus_fits_the_device_and_the_dry_run_passes_on_it(tmp_path) -> None:
    """The real limits: the prepared corpus packed at the recipe's 30 MiB, with the checkout that
    would travel beside it, and the dry run on that pack."""
    from ikmo.paths import cache_dir
    from ikmo.text import load_text_encoder

    data = cache_dir() / "data" / "open+bandai2"
    if not (data / "train.txt").is_file():
        pytest.skip("needs the prepared corpus (ikmo data prepare; CI prepares it from ../shared)")
    pack = tmp_path / "pack.safetensors"
    report = write_pack(MotionDataset(data, "train", warn=False), pack, load_text_encoder("minilm"))
    assert report.bytes <= 30 * MIB and report.clips > 100
    limits = check_inputs(pack, REPO)
    assert not limits.problems, limits.problems
    done = subprocess.run(["bash", str(REPO / "scripts" / "train_gpu.sh"), "--dry-run", "--quiet", "--pack", str(pack)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0 and "within the device's limits" in done.stdout, done.stdout + done.stderr
