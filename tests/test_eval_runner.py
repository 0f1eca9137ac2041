"""The whole evaluation on a synthetic dataset whose captions describe the motions, with tiny
checkpoints and a tiny evaluator trained here: metrics behave, every file is written, the CLI
works, bad combinations of inputs get clear errors."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.errors import CheckpointError
from ikmo.eval import metrics as M
from ikmo.eval.protocol import EvalProtocol, select_methods
from ikmo.eval.runner import draw_sample, evaluate
from tests.test_eval_fixtures import make_class_dataset, train_tiny_models

# A 2-step chain lands on t = 0 at once: its first step runs the late block (9 x 2), then the refinement.
FAST = {"early_iters": 0, "late_iters": 2, "final_iters": 20}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("IKMO_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return make_class_dataset(tmp_path_factory.mktemp("evaldata"), per_class=8)


@pytest.fixture(scope="module")
def model(data, tmp_path_factory) -> Path:
    return train_tiny_models(data, tmp_path_factory.mktemp("evalmodels"))


@pytest.fixture(scope="module")
def evaluator_dir(data, tmp_path_factory) -> Path:
    from ikmo.eval.train import EvaluatorTrainConfig, train_evaluator

    out = tmp_path_factory.mktemp("evaluator") / "ev"
    cfg = EvaluatorTrainConfig(data=str(data), out=str(out), preset="tiny", decomp_steps=60, match_steps=200,
                               batch_size=16, lr=2e-3, eval_every=100)
    train_evaluator(cfg, progress=False, log=lambda m: None)
    return out


@pytest.fixture(scope="module")
def evaluator(evaluator_dir):
    from ikmo.eval.evaluator import load_evaluator

    return load_evaluator(evaluator_dir)


def _real(data: Path, evaluator):
    from ikmo.data.dataset import MotionDataset

    ds = MotionDataset(data, "test", seed=0, warn=False)
    sample = draw_sample(ds, list(range(len(ds))))
    return sample, evaluator.embed_motions(sample.features, sample.lengths), evaluator.embed_texts(sample.tokens)


def test_r_precision_of_real_motions_is_well_above_chance(data, evaluator) -> None:
    sample, motion_emb, text_emb = _real(data, evaluator)
    match = M.r_precision(text_emb, motion_emb, np.random.default_rng(0))
    assert match.batch_size == sample.size >= 16
    assert match.r_precision[2] > 3 * match.chance[2], (match, match.chance)
    assert match.r_precision[0] > 3 * match.chance[0]


def test_fid_of_real_motions_is_zero_against_themselves_and_grows_with_noise(data, evaluator) -> None:
    sample, emb, _ = _real(data, evaluator)
    ref = M.activation_statistics(emb)
    assert abs(M.fid(emb, ref)) < 1e-4  # fewer motions than dimensions: sqrtm's round-off
    rng = np.random.default_rng(1)
    noise = [rng.normal(size=f.shape).astype(np.float32) for f in sample.features]
    std = evaluator.std
    values = []
    for sigma in (0.05, 0.2, 0.5, 1.5):
        noisy = [f + sigma * std * e for f, e in zip(sample.features, noise, strict=True)]
        values.append(M.fid(evaluator.embed_motions(noisy, sample.lengths), ref))
    assert all(b > a for a, b in itertools.pairwise(values)), values
    assert values[0] > 0


def test_cli_eval_writes_every_file_and_the_paper_tables(data, model, evaluator_dir, tmp_path) -> None:
    from ikmo.cli import app

    out = tmp_path / "out"
    args = ["eval", "--data", str(data), "--model", str(model), "--evaluator", str(evaluator_dir), "--limit", "3",
            "--rotations", "--replications", "2", "--steps", "2", "--out", str(out), "--quiet"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    for name in ("results.json", "results.csv", "results.md", "control_errors.png", "quality.png"):
        assert (out / name).stat().st_size > 200, name
    res = json.loads((out / "results.json").read_text())
    assert res["data"]["evaluated_items"] == 3 and res["protocol"]["first"] and res["protocol"]["replications"] == 2
    methods = {r["method"] for r in res["rows"]}
    assert methods == {"real", "ours", "no-optimization", "no-controlnet", "no-foot-plant", "single-mechanism", "ours+rot",
                       "no-rotation", "no-rotation+rot"}
    levels = {r["level"] for r in res["rows"]}
    assert levels == {"1", "2", "5", "25%", "100%", "mean"}
    ours = next(r for r in res["rows"] if r["method"] == "ours" and r["level"] == "mean")["metrics"]
    assert len(ours["traj_err_50"]["values"]) == 2 and ours["traj_err_50"]["ci95"] is not None
    assert ours["multimodality"]["mean"] > 0
    assert 0 <= ours["skating_ratio_cleaned"]["mean"] <= ours["skating_ratio"]["mean"] + 0.05
    real = next(r for r in res["rows"] if r["method"] == "real" and r["level"] == "mean")["metrics"]
    assert real["avg_err"]["mean"] == pytest.approx(0, abs=1e-6) and real["pose_dist"]["mean"] == pytest.approx(0, abs=1e-6)
    md = (out / "results.md").read_text()
    for title in ("Table 1", "Table 3", "Table 4", "Table 5", "Claims of the paper", "Per sparsity level", "ikmo eval --data"):
        assert title in md, title
    assert " ± " in md
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + 9 * 6 and csv_lines[0].startswith("method,label,condition")
    tables = CliRunner().invoke(app, ["eval", "--table", "paper", "--results", str(out), "--results", str(out / "results.json")])
    assert tables.exit_code == 0, tables.output
    text = (out / "paper_tables.md").read_text()
    assert "Table 5" in text and "[final]" in text  # two results files: one row per model


def test_a_missing_variant_is_skipped_with_the_reason(data, model, evaluator, tmp_path) -> None:
    bare = tmp_path / "bare"
    shutil.copytree(model, bare, ignore=shutil.ignore_patterns("variants"))
    proto = EvalProtocol(name="t", motions=3, levels=("1",), steps=2, guidance=FAST, mm_motions=0, mm_level="1")
    res = evaluate(bare, data, select_methods(["none", "single-mechanism"], rotations=True), proto, evaluator, progress=False,
                   log=lambda m: None)
    assert {s["method"] for s in res["skipped"]} == {"single-mechanism", "no-rotation", "no-rotation+rot"}
    assert "no variant 'single'" in res["skipped"][0]["reason"]
    from ikmo.eval.tables import paper_tables

    text = paper_tables([res])
    assert "Not evaluated: Single mechanism" in text and "not checked" in text


def test_the_same_protocol_gives_the_same_numbers(data, model, evaluator) -> None:
    proto = EvalProtocol(name="t", motions=3, levels=("5",), steps=2, guidance=FAST, mm_motions=0, mm_level="5", seed=3)
    runs = [evaluate(model, data, select_methods(["none"], False), proto, evaluator, progress=False) for _ in range(2)]
    assert [r["metrics"] for r in runs[0]["rows"]] == [r["metrics"] for r in runs[1]["rows"]]


def test_inputs_that_do_not_fit_get_clear_errors(data, model, evaluator, tmp_path) -> None:
    kit = tmp_path / "kit"
    (kit / "new_joint_vecs").mkdir(parents=True)
    (kit / "texts").mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        np.save(kit / "new_joint_vecs" / f"k{i}.npy", rng.normal(size=(60, 251)).astype(np.float32))
        (kit / "texts" / f"k{i}.txt").write_text("a person walks.##0.0#0.0\n")
    np.save(kit / "Mean.npy", np.zeros(251, dtype=np.float32))
    np.save(kit / "Std.npy", np.ones(251, dtype=np.float32))
    for split in ("train", "test"):
        (kit / f"{split}.txt").write_text("k0\nk1\nk2\n")
    proto = EvalProtocol(name="t", motions=2, levels=("1",), steps=2, mm_motions=0, mm_level="1")
    with pytest.raises(CheckpointError, match=r"263-dim features \(humanml3d\), but .*Mean\.npy says the data has 251-dim"):
        evaluate(model, kit, select_methods(["none"], False), proto, evaluator, progress=False)
    base = model.parent.parent / "base" / "final"
    with pytest.raises(CheckpointError, match="without a Motion ControlNet"):
        evaluate(base, data, select_methods(["none"], False), proto, evaluator, progress=False)
    with pytest.raises(CheckpointError, match="no checkpoint there"):
        evaluate(tmp_path / "nothing", data, select_methods(["none"], False), proto, evaluator, progress=False)
