"""MotionDataset on HumanML3D-layout folders: the field's length/crop/caption rules, skips with
reasons, bad folders, KIT width, collation, DataLoader workers, the real reference motion."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from ikmo.data import MotionDataset, collate_motions
from ikmo.errors import DataError, ShapeError
from tests.fixtures_data import synth

D = 263


def _motion(n: int, rng: np.random.Generator, d: int = D) -> np.ndarray:
    return rng.normal(size=(n, d)).astype(np.float32)


@pytest.fixture
def folder(tmp_path, rng):
    motions = {
        "a": _motion(120, rng),  # kept
        "b": _motion(39, rng),  # too short (< 40)
        "c": _motion(199, rng),  # longest kept (< 200)
        "d": _motion(200, rng),  # too long
        "e": _motion(300, rng),  # whole too long, but its sub-clip is fine
        "f": _motion(80, rng, d=251),  # wrong width
        "g": _motion(60, rng),  # a text line that does not parse + a good one
        "n": _motion(60, rng),  # NaN
    }
    motions["n"][3, 7] = np.nan
    texts = {
        "a": "a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\nsomeone strolls.#someone/PRON stroll/VERB#nan#nan\n",
        "b": "short.##0.0#0.0\n",
        "c": "long one.##0.0#0.0\n",
        "d": "too long.##0.0#0.0\n",
        "e": "the first part.#the/DET#0.0#5.0\n",
        "f": "wide.##0.0#0.0\n",
        "g": "broken line without fields\nok caption.##0.0#0.0\n",
        "n": "nan.##0.0#0.0\n",
    }
    mean = rng.normal(size=D).astype(np.float32)
    std = rng.uniform(0.5, 2.0, size=D).astype(np.float32)
    ids = ["a", "b", "c", "d", "e", "f", "g", "n", "missing"]
    return synth.humanml_folder(tmp_path / "hml", motions, texts, {"train": ids, "val": ["a"]}, mean, std)


def test_field_rules_and_reported_skips(folder):
    with pytest.warns(UserWarning, match=r"skipped \d+ item"):
        ds = MotionDataset(folder, "train", seed=0)
    assert sorted(ds.ids) == ["a", "c", "e@0-5", "g"]
    reasons = dict(ds.skipped)
    assert "outside [40, 200)" in reasons["b"]
    assert "outside [40, 200)" in reasons["d"]
    assert "shape (80, 251), expected [T, 263]" in reasons["f"]
    assert "NaN" in reasons["n"]
    assert "no motion file new_joint_vecs/missing.npy" in reasons["missing"]
    assert "texts/g.txt:1: expected 'caption#tokens#start#end'" in reasons["g"]
    assert ds.skeleton.name == "humanml3d" and ds.fps == 20.0
    assert ds.captions(ds.ids.index("a")) == ["a person walks.", "someone strolls."]


def test_items_are_normalised_windows_of_multiples_of_four(folder):
    ds = MotionDataset(folder, "train", seed=1, warn=False)
    seen_lengths = set()
    for _ in range(40):
        for i in range(len(ds)):
            item = ds[i]
            n = item["length"]
            assert item["motion"].shape == (n, D) and item["motion"].dtype == torch.float32
            assert n % 4 == 0 and n <= 196
            raw = ds.raw_motion(i)
            assert n in ((min(len(raw), 196) // 4) * 4, (min(len(raw), 196) // 4 - 1) * 4)
            window = item["motion"].numpy() * ds.std + ds.mean
            starts = [s for s in range(len(raw) - n + 1) if np.allclose(raw[s], window[0], atol=1e-4)]
            assert starts and np.allclose(raw[starts[0] : starts[0] + n], window, atol=1e-4)
            seen_lengths.add((item["id"], n))
    # "one time in three one unit shorter": both lengths occur for a long item.
    assert {n for i, n in seen_lengths if i == "c"} == {196, 192}
    e = ds[ds.ids.index("e@0-5")]
    assert e["caption"] == "the first part." and e["tokens"] == ["the/DET"]
    assert len(ds.raw_motion(ds.ids.index("e@0-5"))) == 100  # 5 s at 20 fps


def test_seed_makes_crops_reproducible(folder):
    a = MotionDataset(folder, "train", seed=3, warn=False)
    b = MotionDataset(folder, "train", seed=3, warn=False)
    for i in range(len(a)):
        x, y = a[i], b[i]
        assert x["length"] == y["length"] and torch.equal(x["motion"], y["motion"]) and x["caption"] == y["caption"]


def test_strict_raises_on_the_first_problem(folder):
    with pytest.raises(DataError, match="b: length 39 frames outside"):
        MotionDataset(folder, "train", strict=True)


def test_not_a_dataset_folder(tmp_path, folder):
    with pytest.raises(DataError, match="dataset folder not found"):
        MotionDataset(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match=r"missing new_joint_vecs/, texts/, Mean.npy, Std.npy, train.txt"):
        MotionDataset(empty)
    (folder / "Std.npy").unlink()
    with pytest.raises(DataError, match=r"missing Std.npy"):
        MotionDataset(folder)
    np.save(folder / "Std.npy", np.ones(D, np.float32))
    with pytest.raises(DataError, match=r"missing test.txt"):
        MotionDataset(folder, "test")


def test_bad_statistics(folder):
    np.save(folder / "Std.npy", np.zeros(D, np.float32))
    with pytest.raises(DataError, match="263 entries are not positive"):
        MotionDataset(folder)
    np.save(folder / "Std.npy", np.ones(100, np.float32))
    with pytest.raises(DataError, match=r"Mean.npy has shape \(263,\) but Std.npy has \(100,\)"):
        MotionDataset(folder)
    np.save(folder / "Mean.npy", np.ones(100, np.float32))
    with pytest.raises(DataError, match="100 dims fit no known skeleton"):
        MotionDataset(folder)


def test_split_file_problems(folder):
    (folder / "val.txt").write_text("a\na\n")
    with pytest.raises(DataError, match=r"val.txt:2: id 'a' is listed twice"):
        MotionDataset(folder, "val")
    (folder / "val.txt").write_text("b\n")
    with pytest.raises(DataError, match="split 'val' has no usable motion"):
        MotionDataset(folder, "val", warn=False)


def test_kit_width_uses_the_kit_skeleton(tmp_path, rng):
    motions = {"k1": _motion(30, rng, 251), "k2": _motion(23, rng, 251)}
    texts = {k: "a person jumps.##0.0#0.0\n" for k in motions}
    root = synth.humanml_folder(tmp_path / "kit", motions, texts, {"train": list(motions)}, np.zeros(251), np.ones(251))
    ds = MotionDataset(root, warn=False)
    assert ds.skeleton.name == "kit" and ds.fps == 12.5 and ds.min_frames == 24
    assert ds.ids == ["k1"] and "outside [24, 200)" in dict(ds.skipped)["k2"]


def test_collate_pads_and_masks(folder):
    ds = MotionDataset(folder, "train", seed=0, warn=False)
    batch = collate_motions([ds[i] for i in range(len(ds))])
    b = len(ds)
    lengths = batch["length"]
    assert batch["motion"].shape == (b, int(lengths.max()), D) and lengths.dtype == torch.long
    assert batch["mask"].dtype == torch.bool and torch.equal(batch["mask"].sum(1), lengths)
    for i in range(b):
        assert torch.all(batch["motion"][i, lengths[i] :] == 0)
    assert len(batch["caption"]) == b and len(batch["id"]) == b
    assert collate_motions([ds[0]], pad_to=200)["motion"].shape[1] == 200
    with pytest.raises(ShapeError, match="shorter than the longest item"):
        collate_motions([ds[0]], pad_to=4)


def test_dataloader_with_workers(folder):
    ds = MotionDataset(folder, "train", seed=0, warn=False)
    loader = DataLoader(ds, batch_size=2, shuffle=True, num_workers=2, collate_fn=collate_motions)
    seen = []
    for _ in range(2):
        for batch in loader:
            assert batch["motion"].shape[0] <= 2 and batch["motion"].shape[2] == D
            seen.extend(batch["id"])
    assert sorted(seen) == sorted(ds.ids * 2)


def test_real_reference_motion(shared, tmp_path):
    """The real 012314 (features and the dataset's own Mean/Std) in a HumanML3D layout."""
    ref = shared / "reference" / "humanml3d"
    root = tmp_path / "real"
    (root / "new_joint_vecs").mkdir(parents=True)
    (root / "texts").mkdir()
    shutil.copy(ref / "new_joint_vecs" / "012314.npy", root / "new_joint_vecs" / "012314.npy")
    shutil.copy(ref / "Mean.npy", root / "Mean.npy")
    shutil.copy(ref / "Std.npy", root / "Std.npy")
    (root / "texts" / "012314.txt").write_text("a person walks.#a/DET person/NOUN walk/VERB#0.0#0.0\n")
    split = next(s for s in ("train", "val", "test") if "012314" in (ref / f"{s}.txt").read_text().split())
    real_ids = (ref / f"{split}.txt").read_text().split()
    (root / f"{split}.txt").write_text("\n".join(real_ids) + "\n")  # the real split: every other id is missing here
    ds = MotionDataset(root, split, seed=0, warn=False)
    assert ds.ids == ["012314"] and len(ds.skipped) == len(real_ids) - 1
    raw = np.load(ref / "new_joint_vecs" / "012314.npy")
    item = ds[0]
    mean, std = np.load(ref / "Mean.npy"), np.load(ref / "Std.npy")
    assert item["length"] in (168, 164)
    got = item["motion"].numpy() * std + mean
    start = int(np.argmin([np.abs(raw[s] - got[0]).max() for s in range(len(raw) - item["length"] + 1)]))
    np.testing.assert_allclose(got, raw[start : start + item["length"]], atol=1e-5)
