"""The evaluation's statistics and sampling: stratified take-disjoint draws, distinct-content
R-precision batches, KID, the fast FID, bootstrap intervals, paired comparisons and Holm."""

from __future__ import annotations

import numpy as np
import pytest

from ikmo.eval import metrics as M
from ikmo.eval import stats
from ikmo.eval.selection import ItemInfo, _shares, content_batches, stratified_items


def _infos() -> list[ItemInfo]:
    out = []
    for t in range(60):  # source a: 60 takes, a clip and its mirror each
        for mirror in ("", "M"):
            out.append(ItemInfo(f"{mirror}a{t}", f"a:{t}", "a", f"content{t % 7}"))
    for t in range(20):  # source b: 20 takes
        out.append(ItemInfo(f"b{t}", f"b:{t}", "b", f"desc{t}"))
    return out


def test_a_stratified_draw_takes_one_item_per_take_in_the_sources_proportions() -> None:
    infos = _infos()
    picked = stratified_items(infos, 40, seed=0)
    assert len(picked) == 40 and picked == sorted(picked)
    takes = [infos[i].take for i in picked]
    assert len(set(takes)) == 40  # take-disjoint
    by_source = {s: sum(infos[i].source == s for i in picked) for s in ("a", "b")}
    assert by_source == {"a": 30, "b": 10}  # 60 : 20 takes
    assert stratified_items(infos, 40, seed=0) == picked and stratified_items(infos, 40, seed=1) != picked
    assert stratified_items(infos, None, seed=0) == list(range(len(infos)))


def test_a_source_filter_keeps_the_draw_inside_its_sources() -> None:
    """The held-out-source check: a run without source a draws only b's takes, one per take;
    with no filter the draw is the plain stratified one; a name not in the split is refused."""
    from ikmo.errors import DataError
    from ikmo.eval.protocol import EvalProtocol
    from ikmo.eval.runner import select_items

    infos = _infos()
    assert select_items(infos, EvalProtocol(motions=40)) == stratified_items(infos, 40, seed=0)
    only_b = select_items(infos, EvalProtocol(motions=16, exclude_sources=("a",)))
    assert len(only_b) == 16 and {infos[i].source for i in only_b} == {"b"} and len({infos[i].take for i in only_b}) == 16
    assert select_items(infos, EvalProtocol(motions=16, sources=("b",))) == only_b
    assert {infos[i].source for i in select_items(infos, EvalProtocol(motions=None, sources=("b",)))} == {"b"}
    with pytest.raises(DataError, match=r"\['c'\] not in the test split; its sources are \['a', 'b'\]"):
        select_items(infos, EvalProtocol(exclude_sources=("c",)))
    with pytest.raises(DataError, match=r"0 test motion\(s\) left with only \['c'\]|not in the test split"):
        select_items(infos, EvalProtocol(sources=("c",)))
    with pytest.raises(ValueError, match=r"\['a'\] both kept and excluded"):
        EvalProtocol(sources=("a",), exclude_sources=("a",))
    with pytest.raises(ValueError, match="each level once"):
        EvalProtocol(levels=("5", "5"))
    with pytest.raises(ValueError, match="protocol smoothing"):
        EvalProtocol(smoothing=float("nan"))
    assert EvalProtocol.from_dict({"name": "old"}).smoothing == 0.0  # results made before the jitter removal


def test_shares_give_every_source_one_and_never_more_than_it_has() -> None:
    assert _shares({"a": 100, "b": 1, "c": 3}, 10) == {"a": 8, "b": 1, "c": 1}
    assert sum(_shares({"a": 5, "b": 5}, 7).values()) == 7
    assert _shares({"a": 2, "b": 1}, 10) == {"a": 2, "b": 1}


def test_content_batches_hold_distinct_contents() -> None:
    keys = [f"k{i % 40}" for i in range(200)]
    batches = content_batches(keys, np.random.default_rng(0), 32)
    assert batches and all(len(b) == 32 and len({keys[i] for i in b}) == 32 for b in batches)
    assert len({i for b in batches for i in b}) == 32 * len(batches)  # no position twice
    few = content_batches(["x", "y", "x", "z"], np.random.default_rng(0), 32)
    assert len(few) == 1 and sorted(["x", "y", "x", "z"][i] for i in few[0]) == ["x", "y", "z"]


def test_r_precision_per_pair_matches_the_batch_definition() -> None:
    rng = np.random.default_rng(0)
    text = rng.normal(size=(64, 8))
    motion = text + 0.8 * rng.normal(size=(64, 8))
    batches = [list(range(32)), list(range(32, 64))]
    got = stats.match_values(text, motion, batches)
    ref = M.r_precision(text, motion, None, 32)
    assert [float(np.mean(got[f"r_precision_top{k}"])) for k in (1, 2, 3)] == pytest.approx(list(ref.r_precision))
    assert float(np.mean(got["matching_score"])) == pytest.approx(ref.matching_score)


def test_shuffled_captions_give_chance_r_precision() -> None:
    rng = np.random.default_rng(1)
    keys = [f"c{i}" for i in range(320)]
    text = rng.normal(size=(320, 16))
    motion = text + 0.1 * rng.normal(size=(320, 16))
    batches = content_batches(keys, rng, 32)
    perm = stats.shuffled_pairs(320, keys, rng)
    assert all(keys[perm[i]] != keys[i] for i in range(320))
    own = np.nanmean(stats.match_values(text, motion, batches)["r_precision_top3"])
    shuffled = np.nanmean(stats.match_values(text[perm], motion, batches)["r_precision_top3"])
    assert own > 0.95 and abs(shuffled - 3 / 32) < 0.05


def test_the_fast_fid_equals_the_reference_formula() -> None:
    rng = np.random.default_rng(2)
    real = rng.normal(size=(400, 12))
    gen = 0.3 + 1.2 * rng.normal(size=(90, 12))
    ref = stats.Reference(real)
    assert ref.fid(gen) == pytest.approx(M.fid(gen, real), rel=1e-6, abs=1e-8)
    assert ref.fid(real) == pytest.approx(0.0, abs=1e-6)


def test_kid_is_unbiased_near_zero_for_one_distribution_and_grows_with_a_shift() -> None:
    rng = np.random.default_rng(3)
    y = rng.normal(size=(500, 8))
    same = [stats.kid(rng.normal(size=(40, 8)), y) for _ in range(50)]
    assert abs(np.mean(same)) < 3 * np.std(same) / np.sqrt(50)  # unbiased: mean zero at n = 40
    assert stats.kid(rng.normal(size=(40, 8)) + 1.0, y) > 10 * np.std(same)
    # The definition, written out for a tiny case.
    x, z = rng.normal(size=(3, 2)), rng.normal(size=(4, 2))

    def k(a, b):
        return (a @ b / 2 + 1) ** 3

    xx = sum(k(x[i], x[j]) for i in range(3) for j in range(3) if i != j) / 6
    zz = sum(k(z[i], z[j]) for i in range(4) for j in range(4) if i != j) / 12
    xz = sum(k(x[i], z[j]) for i in range(3) for j in range(4)) / 12
    assert stats.kid(x, z) == pytest.approx(xx + zz - 2 * xz)


def test_per_motion_estimates_and_their_bootstrap() -> None:
    values = np.array([[[1.0, 2.0, np.nan, 3.0], [2.0, 2.0, 2.0, 2.0]]])  # [1 seed, 2 levels, 4 motions]
    assert stats.per_motion_estimate(values) == pytest.approx((2.0 + 2.0) / 2)
    idx = stats.bootstrap_indices(4, 500, 0)
    reps = stats.per_motion_replicates(values, idx)
    assert reps.shape == (500,) and np.all(np.isfinite(reps)) and reps.min() >= 1.5 and reps.max() <= 2.5


def test_a_paired_comparison_sees_a_shift_that_an_unpaired_one_would_miss() -> None:
    rng = np.random.default_rng(4)
    base = rng.normal(0, 1.0, size=200)  # motions differ a lot from each other ...
    a, b = base + 0.05, base + rng.normal(0, 0.01, size=200)  # ... the methods by 5 cm
    idx = stats.bootstrap_indices(200, 1000, 0)
    ra = stats.per_motion_replicates(a[None, None], idx)
    rb = stats.per_motion_replicates(b[None, None], idx)
    c = stats.compare("avg_err", "a", "b", "mean", a.mean(), b.mean(), ra, rb)
    assert c.lo > 0.04 and c.hi < 0.06 and c.p < 1e-10  # small enough to survive a Holm correction
    same = stats.compare("avg_err", "a", "a", "mean", a.mean(), a.mean(), ra, ra)
    assert same.difference == 0.0 and same.p == 1.0


def test_holm_adjusts_in_step_down_order_and_a_finding_needs_the_margin() -> None:
    cs = [stats.Comparison(f"m{i}", "a", "b", "mean", d, d - 1, d + 1, p) for i, (d, p) in
          enumerate([(1.0, 0.01), (2.0, 0.04), (0.1, 0.03), (5.0, 0.5)])]
    out = stats.holm(cs, {"m0": 0.5, "m1": 3.0, "m2": 0.01})
    assert [c.p_holm for c in out] == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert [c.finding for c in out] == [True, False, False, False]  # m1: not significant after Holm
    assert stats.holm(cs[:1], {"m0": 2.0})[0].finding is False  # significant but inside the margin


def test_the_reference_kid_equals_the_two_sample_kid() -> None:
    rng = np.random.default_rng(5)
    real, gen = rng.normal(size=(300, 6)), 0.2 + rng.normal(size=(50, 6))
    assert stats.Reference(real).kid(gen) == pytest.approx(stats.kid(gen, real), rel=1e-9, abs=1e-12)


def test_half_samples_have_no_repeats_and_their_spread_matches_the_full_sample() -> None:
    idx = stats.half_samples(80, 300, 0)
    assert idx.shape == (300, 40) and all(len(set(row)) == 40 for row in idx)
    # The mean of n = 80 values: its half-sample spread approximates its sampling spread sd/sqrt(80).
    rng = np.random.default_rng(6)
    x = rng.normal(size=80)
    spread = np.std([x[row].mean() for row in idx])
    assert spread == pytest.approx(1 / np.sqrt(80), rel=0.3)


def test_repeated_batch_draws_judge_every_pair_among_distinct_contents() -> None:
    from ikmo.eval.selection import content_batch_draws

    keys = [f"k{i % 40}" for i in range(80)]  # 40 contents, each twice: one disjoint batch of 32 at most
    assert len(content_batches(keys, np.random.default_rng(0), 32)) <= 2
    draws = content_batch_draws(keys, np.random.default_rng(0), 32, 9)
    assert len(draws) == 9 and all(len({keys[i] for i in b}) == 32 for b in draws)
    seen = {i for b in draws for i in b}
    assert len(seen) > 70
    rng = np.random.default_rng(7)
    text = rng.normal(size=(80, 8))
    got = stats.match_values(text, text + 0.01 * rng.normal(size=(80, 8)), draws)
    hits = got["r_precision_top1"][sorted(seen)]
    assert np.all(hits == 1.0) and np.isnan(got["r_precision_top1"]).sum() == 80 - len(seen)


def test_a_half_sample_comparison_uses_the_spread_of_the_differences() -> None:
    rng = np.random.default_rng(8)
    a, b = rng.normal(1.0, 0.1, 200), rng.normal(0.0, 0.1, 200)
    c = stats.compare("fid", "a", "b", "mean", 1.0, 0.0, a, b, spread=True)
    sd = np.std(a - b, ddof=1)
    assert c.lo == pytest.approx(1.0 - 1.96 * sd) and c.hi == pytest.approx(1.0 + 1.96 * sd) and c.p < 1e-6


def test_non_inferiority_reads_the_interval_against_the_margin() -> None:
    from ikmo.eval.compare import non_inferiority

    def c(metric, lo, hi, margin=1.0):
        return {"metric": metric, "lo": lo, "hi": hi, "margin": margin}

    assert non_inferiority(c("fid", -3.0, 0.9)) == "non-inferior"  # lower is better: only the upper end counts
    assert non_inferiority(c("fid", 0.5, 1.5)) == "inconclusive"
    assert non_inferiority(c("fid", 1.2, 2.0)) == "worse"
    assert non_inferiority(c("r_precision_top3", -0.9, 3.0)) == "non-inferior"  # higher is better: the lower end
    assert non_inferiority(c("r_precision_top3", -2.0, -1.1)) == "worse"
    assert non_inferiority(c("diversity", -0.5, 0.5)) == "non-inferior"  # judged by closeness: both ends
    assert non_inferiority(c("diversity", -1.5, 0.5)) == "inconclusive"
    assert non_inferiority(c("fid", -1.0, 0.0, margin=None)) == "inconclusive"
    assert non_inferiority(c("traj_err_50", 0.0, 0.0, margin=0.0)) == "non-inferior"  # both meet it exactly: a tie
    jerk = {**c("jerk", -0.5, 0.9), "judged": "distance to real"}  # closeness to real: lower distance is better
    assert non_inferiority(jerk) == "non-inferior" and non_inferiority({**jerk, "lo": 1.1, "hi": 2.0}) == "worse"


def test_the_eval_flags_choose_levels_sources_and_smoothing() -> None:
    """`ikmo eval --level 1 --level 2 --exclude-source bandai2 --smoothing 0`: the protocol runs
    those levels (multimodality moves to the first, its own is not run), keeps the other
    sources and turns the jitter removal off; the default protocol keeps its own."""
    from ikmo.eval.cli import _protocol
    from ikmo.eval.protocol import PROTOCOLS

    flags = {"seeds": None, "steps": None, "seed": None, "motions": None, "limit": None}
    p = _protocol("default", False, False, None, **flags, smoothing=0.0, levels=("1", "2"), sources=None, exclude_sources=("bandai2",))
    assert (p.levels, p.mm_level, p.exclude_sources, p.smoothing) == (("1", "2"), "1", ("bandai2",), 0.0)
    assert _protocol("default", False, False, None, **flags, smoothing=None, levels=None, sources=None, exclude_sources=None) == PROTOCOLS["default"]
    with pytest.raises(ValueError, match="sparsity level"):
        _protocol("default", False, False, None, **flags, smoothing=None, levels=("x",), sources=None, exclude_sources=None)


def test_the_guidance_flag_sets_motion_optimization_over_the_protocol() -> None:
    """`ikmo eval --guidance final_iters=1000 --guidance early_cap=none`: typed values laid over
    the protocol's own settings (the fast schedule's retry_rounds=0 stays); an unknown key, a
    value of the wrong kind or one out of range is refused by name."""
    from ikmo.diffusion.guidance import GuidanceConfig, parse_overrides
    from ikmo.eval.cli import _protocol
    from ikmo.eval.protocol import PROTOCOLS

    flags = {"seeds": None, "steps": None, "seed": None, "motions": None, "limit": None, "smoothing": None, "levels": None,
             "sources": None, "exclude_sources": None}
    p = _protocol("default", False, False, None, **flags, guidance=("final_iters=1000", "tau=12.5", "early_cap=none"))
    assert p.guidance == {**PROTOCOLS["default"].guidance, "final_iters": 1000, "tau": 12.5, "early_cap": None}
    assert GuidanceConfig(**p.guidance).final_iters == 1000 and PROTOCOLS["default"].guidance.get("final_iters") is None
    assert parse_overrides(["objective=joints"]) == {"objective": "joints"}
    for bad, match in (("final_iter=10", "KEY one of"), ("final_iters", "KEY=VALUE"), ("final_iters=1.5", "expects int"),
                       ("tau=-1", "non-negative"), ("objective=x", "objective")):
        with pytest.raises(ValueError, match=match):
            parse_overrides([bad])
