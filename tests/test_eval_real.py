"""Evaluation on the prepared open corpus and the shipped default model (skipped when absent:
`ikmo data prepare`, `ikmo train evaluator --data DIR`, and the default model's training make them)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from ikmo.errors import MissingResourceError
from ikmo.paths import cache_dir


@pytest.fixture(scope="module")
def prepared() -> Path:
    path = cache_dir() / "data" / "open+bandai2"
    if not (path / "test.txt").is_file():
        pytest.skip(f"needs the prepared corpus at {path} (run `ikmo data prepare`)")
    return path


@pytest.fixture(scope="module")
def real_evaluator(prepared):
    from ikmo.eval.evaluator import find_evaluator

    try:
        return find_evaluator(prepared)
    except MissingResourceError as e:
        pytest.skip(f"needs an evaluator for {prepared}: {e}")


def test_ground_truth_r_precision_is_well_above_chance_on_the_prepared_corpus(prepared, real_evaluator) -> None:
    from ikmo.data.dataset import MotionDataset
    from ikmo.eval import metrics as M
    from ikmo.eval.runner import draw_sample

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(prepared, "test", seed=0, warn=False)
    sample = draw_sample(ds, list(range(0, len(ds), max(1, len(ds) // 320)))[:320])
    motion = real_evaluator.embed_motions(sample.features, sample.lengths)
    text = real_evaluator.embed_texts(sample.tokens)
    match = M.r_precision(text, motion, np.random.default_rng(0))
    assert match.r_precision[2] > 2 * match.chance[2], match
    half = len(motion) // 2
    ref = M.activation_statistics(motion[:half])
    assert M.fid(motion[:half], ref) < 1e-3 < M.fid(motion[:half] + 0.5 * np.random.default_rng(1).normal(size=motion[:half].shape), ref)


@pytest.mark.slow
def test_quick_evaluation_of_the_default_model(prepared, real_evaluator, tmp_path) -> None:
    from ikmo.eval.protocol import PROTOCOLS, select_methods
    from ikmo.eval.report import write_results
    from ikmo.eval.runner import evaluate
    from ikmo.pipeline import default_checkpoint_path

    if not (default_checkpoint_path() / "config.json").is_file():
        pytest.skip(f"needs the shipped default model at {default_checkpoint_path()}")
    proto = PROTOCOLS["quick"].with_overrides(motions=4, first=True, levels=("1", "25%"), mm_level="1")
    res = evaluate(None, None, select_methods(["none", "no-optimization"], False), proto, real_evaluator, progress=False)
    paths = write_results(res, tmp_path)
    assert all(p.is_file() for p in paths.values())
    ours = next(r for r in res["rows"] if r["method"] == "ours" and r["level"] == "mean")["metrics"]
    assert np.isfinite(ours["fid"]["mean"]) and ours["pelvis_avg_err"]["mean"] < 0.5
