"""Mean/Std as HumanML3D computes them, and take-based splits."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ikmo.data.splits import assign_splits
from ikmo.data.stats import feature_groups, mean_std
from ikmo.skeleton import HUMANML3D, KIT


def test_mean_std_matches_a_direct_computation(rng):
    motions = [rng.normal(loc=3.0, scale=rng.uniform(0.1, 5.0, size=263), size=(n, 263)) for n in (50, 80, 13)]
    mean, std, warnings = mean_std(motions, HUMANML3D)
    allx = np.concatenate(motions)
    np.testing.assert_allclose(mean, allx.mean(axis=0), rtol=1e-6, atol=1e-6)
    direct = allx.std(axis=0)
    for g in feature_groups(HUMANML3D):
        np.testing.assert_allclose(std[g], direct[g].mean(), rtol=1e-5)
    assert mean.dtype == np.float32 and std.dtype == np.float32 and not warnings


def test_groups_are_those_of_the_real_std(shared):
    """HumanML3D's released Std.npy is constant exactly over our feature groups."""
    std = np.load(shared / "reference" / "humanml3d" / "Std.npy")
    runs = [0] + [i for i in range(1, len(std)) if std[i] != std[i - 1]] + [len(std)]
    assert [slice(a, b) for a, b in itertools.pairwise(runs)] == feature_groups(HUMANML3D)
    kit = np.load(shared / "reference" / "omnicontrol" / "kit_std.npy")
    assert kit.shape == (KIT.feature_dim,)


def test_constant_group_gets_unit_std():
    x = np.random.default_rng(0).normal(size=(30, 263))
    x[:, 259:263] = 1.0
    _, std, warnings = mean_std([x], HUMANML3D)
    assert np.all(std[259:263] == 1.0) and "contacts" in warnings[0]


def test_splits_are_deterministic_disjoint_and_proportional():
    groups = {f"take{i:04d}": f"g{i % 7}" for i in range(2000)}
    a = assign_splits(groups)
    b = assign_splits(dict(reversed(list(groups.items()))))
    assert a == b
    counts = {s: sum(v == s for v in a.values()) for s in ("train", "val", "test")}
    assert counts == pytest.approx({"train": 1600, "val": 100, "test": 300}, abs=7)
    for g in {f"g{i}" for i in range(7)}:
        in_group = [t for t, gg in groups.items() if gg == g]
        assert sum(a[t] == "test" for t in in_group) >= 40  # every stratum reaches the test split


def test_small_groups_still_add_up():
    groups = {f"t{i}": f"group{i}" for i in range(100)}  # one take per group
    counts = {}
    for split in assign_splits(groups).values():
        counts[split] = counts.get(split, 0) + 1
    assert counts == pytest.approx({"train": 80, "val": 5, "test": 15}, abs=1)


def test_bad_fractions():
    with pytest.raises(ValueError, match="sum to 1"):
        assign_splits({"a": "g"}, {"train": 0.5, "test": 0.2})
