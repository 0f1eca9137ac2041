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
from ikmo.eval.compare import compare_runs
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
    args = ["eval", "--data", str(data), "--model", str(model), "--evaluator", str(evaluator_dir), "--motions", "4",
            "--rotations", "--seeds", "2", "--steps", "2", "--out", str(out), "--quiet"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "done in" in result.output and "min)" in result.output
    for name in ("results.json", "results.csv", "results.md", "per_motion.npz", "control_errors.png", "quality.png", "realism.png"):
        assert (out / name).stat().st_size > 200, name
    res = json.loads((out / "results.json").read_text())
    assert res["data"]["evaluated_items"] == 4 and not res["protocol"]["first"] and res["protocol"]["seeds"] == 2
    assert res["data"]["takes"] == 4  # at most one item per take
    methods = {r["method"] for r in res["rows"]}
    keys = {"ours", "no-optimization", "no-controlnet", "single-mechanism", "ours+rot", "no-rotation", "no-rotation+rot"}
    assert methods == {"real", "interpolation", *keys, *(f"{k}@raw" for k in keys)}
    levels = {r["level"] for r in res["rows"]}
    assert levels == {"5", "every10", "25%", "mean"}
    ours = next(r for r in res["rows"] if r["method"] == "ours" and r["level"] == "mean")["metrics"]
    assert len(ours["traj_err_50"]["values"]) == 2 and ours["traj_err_50"]["ci95"] is not None
    assert ours["multimodality"]["mean"] > 0
    for k in ("kid", "jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "keyframe_jerk", "inbetween_error_local"):
        assert ours[k]["mean"] is not None, k
    real = next(r for r in res["rows"] if r["method"] == "real" and r["level"] == "mean")["metrics"]
    assert real["avg_err"]["mean"] == pytest.approx(0, abs=1e-6) and real["pose_dist"]["mean"] == pytest.approx(0, abs=1e-6)
    assert real["inbetween_error"]["mean"] == pytest.approx(0, abs=1e-6) and real["bone_cv"]["mean"] < 1e-5
    assert {c["b"] for c in res["comparisons"]} >= {"no-optimization", "ours@raw", "interpolation", "real"}
    assert all(0 <= c["p_holm"] <= 1 and c["p_holm"] >= c["p"] for c in res["comparisons"])
    assert set(res["sanity"]["r_precision_top3"]) == {"real", "shuffled", "chance"}
    md = (out / "results.md").read_text()
    for title in ("What users receive", "Realism and in-betweening", "In-betweening", "Findings", "Sanity rows", "Noise floor",
                  "sampler's output", "Per source", "Table 1", "Table 4", "Table 5", "Claims of the paper", "ikmo eval --data"):
        assert title in md, title
    assert " ± " in md
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + (2 + 2 * len(keys)) * 4 and csv_lines[0].startswith("method,label,condition")
    tables = CliRunner().invoke(app, ["eval", "--table", "paper", "--results", str(out), "--results", str(out / "results.json")])
    assert tables.exit_code == 0, tables.output
    text = (out / "paper_tables.md").read_text()
    assert "Table 5" in text and "[final]" in text  # two results files: one row per model
    same = CliRunner().invoke(app, ["eval", "compare", str(out), str(out)])
    assert same.exit_code == 0, same.output
    assert "within noise" in same.output and "finding" not in same.output.replace("within noise", "")
    # R-precision is compared pair by pair too, and the pairs' mean is the report's value.
    found = {c["metric"]: c for c in compare_runs(out, out, resamples=50)}
    ours = next(r for r in json.loads((out / "results.json").read_text())["rows"] if r["method"] == "ours" and r["level"] == "mean")
    for key in ("r_precision_top1", "r_precision_top3", "matching_score"):
        assert found[key]["value_a"] == pytest.approx(ours["metrics"][key]["mean"], abs=1e-12), key
        assert found[key]["difference"] == 0.0
    # Two rows of one run pair too (the rotation study: both models under the same rotated poses):
    # each side's value is its own row's, the differences are theirs.
    rotated = {c["metric"]: c for c in compare_runs(out, out, row="ours+rot", resamples=50, row_b="no-rotation+rot")}
    rows = {r["method"]: r["metrics"] for r in json.loads((out / "results.json").read_text())["rows"] if r["level"] == "mean"}
    for key in ("avg_err", "jerk"):
        a, b = rows["ours+rot"][key]["mean"], rows["no-rotation+rot"][key]["mean"]
        assert (rotated[key]["value_a"], rotated[key]["value_b"]) == (pytest.approx(a, abs=1e-9), pytest.approx(b, abs=1e-9)), key
    assert any(c["difference"] != 0.0 for c in rotated.values())
    two = CliRunner().invoke(app, ["eval", "compare", str(out), str(out), "--row", "ours+rot", "--row-b", "no-rotation+rot"])
    assert two.exit_code == 0 and "A = ours+rot of" in two.output, two.output


def test_a_missing_variant_is_skipped_with_the_reason(data, model, evaluator, tmp_path) -> None:
    bare = tmp_path / "bare"
    shutil.copytree(model, bare, ignore=shutil.ignore_patterns("variants"))
    proto = EvalProtocol(name="t", motions=3, levels=("1",), seeds=1, steps=2, guidance=FAST, mm_motions=0, mm_level="1")
    res = evaluate(bare, data, select_methods(["none", "single-mechanism"], rotations=True), proto, evaluator, progress=False,
                   log=lambda m: None)
    assert {s["method"] for s in res["skipped"]} == {"single-mechanism", "no-rotation", "no-rotation+rot"}
    assert "no variant 'single'" in res["skipped"][0]["reason"]
    from ikmo.eval.tables import paper_tables

    text = paper_tables([res])
    assert "Not evaluated: Single mechanism" in text and "not checked" in text


def test_the_same_protocol_gives_the_same_numbers(data, model, evaluator) -> None:
    proto = EvalProtocol(name="t", motions=3, levels=("5",), seeds=1, steps=2, guidance=FAST, mm_motions=0, mm_level="5", seed=3)
    runs = [evaluate(model, data, select_methods(["none"], False), proto, evaluator, progress=False) for _ in range(2)]
    assert [r["metrics"] for r in runs[0]["rows"]] == [r["metrics"] for r in runs[1]["rows"]]


def test_paired_noise_makes_identical_methods_differ_by_exactly_zero(data, model, evaluator) -> None:
    """Two methods with the same settings see the same windows, control frames and initial noise
    per motion and seed; a different batch size changes nothing either."""
    from dataclasses import replace

    from ikmo.eval.protocol import OURS

    twin = replace(OURS, key="twin", label="Ours, again")
    proto = EvalProtocol(name="t", motions=4, levels=("5", "every10"), seeds=2, steps=2, guidance=FAST, mm_motions=0,
                         mm_level="5", batch_size=3)
    res = evaluate(model, data, [OURS, twin], proto, evaluator, progress=False)
    a, b = res["_per_motion"]["ours"], res["_per_motion"]["twin"]
    assert np.array_equal(a["emb"], b["emb"])
    for k in ("avg_err", "jerk", "inbetween_error_local"):
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    versus = [c for c in res["comparisons"] if c["b"] == "twin"]
    assert versus and all(c["difference"] == 0.0 and not c["finding"] for c in versus)
    rebatched = evaluate(model, data, [OURS], replace(proto, batch_size=8), evaluator, progress=False)
    np.testing.assert_allclose(rebatched["_per_motion"]["ours"]["emb"], a["emb"], rtol=0, atol=1e-5)


def test_an_interrupted_run_resumes_from_its_shards(data, model, evaluator, tmp_path) -> None:
    """A run stopped after its first shard picks up the finished shards and gives the numbers of
    an uninterrupted run."""
    import ikmo.eval.runner as runner

    proto = EvalProtocol(name="t", motions=4, levels=("5",), seeds=2, steps=2, guidance=FAST, mm_motions=0, mm_level="5",
                         batch_size=2)
    methods = select_methods(["none"], False)
    whole = evaluate(model, data, methods, proto, evaluator, progress=False)
    original = runner.generate_shard
    calls = {"n": 0}

    def stop_after_one(*a, **kw):
        if calls["n"] == 1:
            raise KeyboardInterrupt
        calls["n"] += 1
        return original(*a, **kw)

    runner.generate_shard = stop_after_one
    try:
        with pytest.raises(KeyboardInterrupt):
            evaluate(model, data, methods, proto, evaluator, progress=False, work_dir=tmp_path / "shards")
    finally:
        runner.generate_shard = original
    notes = []
    resumed = evaluate(model, data, methods, proto, evaluator, progress=False, work_dir=tmp_path / "shards", log=notes.append)
    assert resumed["timing"]["resumed_shards"] == 1 and any("resumed" in n for n in notes)
    timing = resumed["timing"]
    # The reused shard's cost is counted in: compared unrounded, since a tiny shard can take
    # under the 0.1 s the totals are rounded to.
    assert timing["resumed_seconds"] > 0
    assert timing["uninterrupted_seconds"] == pytest.approx(timing["total_seconds"] + timing["resumed_seconds"], abs=0.11)
    assert [r["metrics"] for r in resumed["rows"]] == [r["metrics"] for r in whole["rows"]]


def test_kept_shards_are_reused_per_method_by_the_weights_it_reads(data, model, evaluator, tmp_path) -> None:
    """Retraining one variant or editing the model card keeps the other methods' finished shards;
    a method whose own weights changed is made again. The weights are known by their contents:
    the same bytes written again (a fresh clone, `ikmo train assemble --keep-variants`) keep
    every shard."""
    import os

    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    copy = tmp_path / "model"
    shutil.copytree(model, copy)
    proto = EvalProtocol(name="t", motions=3, levels=("5",), seeds=1, steps=2, guidance=FAST, mm_motions=0, mm_level="5")
    methods = select_methods(["none", "single-mechanism"], False)
    work = tmp_path / "shards"

    def run() -> dict:
        return evaluate(copy, data, methods, proto, evaluator, progress=False, work_dir=work, log=lambda m: None)

    def nudge(path: Path) -> None:
        """The same file with one weight changed (a retrained checkpoint)."""
        with safe_open(path, "pt") as f:
            meta = f.metadata()
        tensors = load_file(path)
        name = next(k for k, v in tensors.items() if v.is_floating_point())
        tensors[name] = tensors[name] + 1e-3
        save_file(tensors, path, metadata=meta)

    def ours(res: dict) -> list:
        return [r["metrics"] for r in res["rows"] if r["method"].startswith("ours")]

    first = run()
    count = {k: len(list(work.glob(f"*/{k}-*.npz"))) for k in ("ours", "single-mechanism")}
    assert first["timing"]["resumed_shards"] == 0 and min(count.values()) >= 1

    (copy / "MODEL_CARD.md").write_text("# edited\n")
    main = copy / "model.safetensors"
    main.write_bytes(main.read_bytes())
    os.utime(main, (main.stat().st_atime, main.stat().st_mtime + 10))
    assert run()["timing"]["resumed_shards"] == sum(count.values())  # nothing read changed
    nudge(copy / "variants" / "single" / "model.safetensors")
    again = run()
    assert again["timing"]["resumed_shards"] == count["ours"]  # single's were made again, ours reused
    assert ours(again) == ours(first)
    nudge(main)  # the main checkpoint (the base every variant runs on)
    assert run()["timing"]["resumed_shards"] == 0
    # Another build of the code that makes or measures the motions (a finishing step changed, a
    # metric added) reuses none.
    import ikmo.eval.runner as runner_module

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(runner_module, "code_fingerprint", lambda: "another build")
        assert run()["timing"]["resumed_shards"] == 0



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
    proto = EvalProtocol(name="t", motions=2, levels=("1",), seeds=1, steps=2, mm_motions=0, mm_level="1")
    with pytest.raises(CheckpointError, match=r"263-dim features \(humanml3d\), but .*Mean\.npy says the data has 251-dim"):
        evaluate(model, kit, select_methods(["none"], False), proto, evaluator, progress=False)
    base = model.parent.parent / "base" / "final"
    with pytest.raises(CheckpointError, match=r"without a Motion ControlNet; ours need one .*--ablation no-controlnet"):
        evaluate(base, data, select_methods(["none"], False), proto, evaluator, progress=False)
    with pytest.raises(CheckpointError, match="no checkpoint there"):
        evaluate(tmp_path / "nothing", data, select_methods(["none"], False), proto, evaluator, progress=False)


def test_two_torchrun_ranks_give_the_numbers_of_one(data, model, evaluator_dir, tmp_path) -> None:
    """``torchrun --nproc_per_node 2`` shares the shards out over two gloo ranks and rank 0
    writes one result, equal to a one-rank run's."""
    import os
    import subprocess
    import sys

    args = ["eval", "--data", str(data), "--model", str(model), "--evaluator", str(evaluator_dir), "--quick", "--motions", "4",
            "--ablation", "none", "--ablation", "no-optimization", "--steps", "2", "--threads", "1", "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAYON_NUM_THREADS": "1"}  # the same arithmetic in both runs
    for launcher, out in (([], "one"), (["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"], "two")):
        cmd = [sys.executable, *launcher, "-m", "ikmo.cli", *args, "--out", str(tmp_path / out)]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    a = json.loads((tmp_path / "one" / "results.json").read_text())
    b = json.loads((tmp_path / "two" / "results.json").read_text())
    assert b["machine"]["ranks"] == 2 and a["machine"]["ranks"] == 1
    assert [(r["method"], r["level"]) for r in a["rows"]] == [(r["method"], r["level"]) for r in b["rows"]]
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        for k, m in ra["metrics"].items():
            if m["mean"] is not None:
                assert rb["metrics"][k]["mean"] == pytest.approx(m["mean"], rel=1e-5, abs=1e-6), (ra["method"], k)
    with np.load(tmp_path / "one" / "per_motion.npz") as za, np.load(tmp_path / "two" / "per_motion.npz") as zb:
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            np.testing.assert_allclose(za[k], zb[k], rtol=1e-5, atol=1e-6, err_msg=k)


def test_margins_come_from_real_halves_and_seed_spread(data, model, evaluator_dir, tmp_path) -> None:
    from ikmo.cli import app

    out = tmp_path / "run"
    run = CliRunner().invoke(app, ["eval", "--data", str(data), "--model", str(model), "--evaluator", str(evaluator_dir),
                                   "--motions", "4", "--seeds", "2", "--ablation", "none", "--steps", "2", "--out", str(out), "--quiet"])
    assert run.exit_code == 0, run.output
    target = tmp_path / "margins.json"
    result = CliRunner().invoke(app, ["eval", "margins", "--data", str(data), "--evaluator", str(evaluator_dir), "--results", str(out),
                                      "--splits", "6", "--out", str(target), "--quiet"])
    assert result.exit_code == 0, result.output
    doc = json.loads(target.read_text())
    assert doc["format"] == "ikmo-eval-margins" and doc["splits"] == 6
    for k in ("fid", "kid", "diversity", "r_precision_top3", "jerk", "bone_cv"):
        assert doc["metrics"][k]["margin"] >= 0 and "real_vs_real" in doc["metrics"][k], k
    assert doc["metrics"]["avg_err"]["from"] == "seeds"  # a control error has no real-vs-real value
    assert doc["real_vs_real"]["fid"]["mean"] > 0 and np.isfinite(doc["real_vs_real"]["kid"]["mean"])
    assert doc["metrics"]["bone_cv"]["real_vs_real"]["p95_abs_difference"] < 1e-5  # real skeletons are rigid
    assert doc["metrics"]["feet_below_floor"]["real_vs_real"]["p95_abs_difference"] == 0.0  # real feet are on the floor

    # A metric added later: --only measures it and keeps every other margin as it was.
    doc["metrics"]["jerk"]["margin"] = 123.0
    del doc["metrics"]["feet_below_floor"]
    target.write_text(json.dumps(doc))
    added = CliRunner().invoke(app, ["eval", "margins", "--data", str(data), "--evaluator", str(evaluator_dir), "--results", str(out),
                                     "--splits", "6", "--out", str(target), "--only", "feet_below_floor", "--quiet"])
    assert added.exit_code == 0, added.output
    again = json.loads(target.read_text())
    assert again["metrics"]["jerk"]["margin"] == 123.0 and again["created"] == doc["created"]
    assert again["metrics"]["feet_below_floor"]["added"] and "real_vs_real" in again["metrics"]["feet_below_floor"]
    wrong = CliRunner().invoke(app, ["eval", "margins", "--data", str(data), "--evaluator", str(evaluator_dir), "--splits", "6",
                                     "--out", str(target), "--only", "no_such_metric", "--quiet"])
    assert wrong.exit_code == 2 and "no_such_metric" in wrong.output


def test_a_killed_full_run_resumes_to_the_numbers_of_an_uninterrupted_one(data, model, evaluator_dir, tmp_path) -> None:
    """``ikmo eval --full`` killed (SIGKILL) after its first shard, then run again: it reuses the
    finished shard and writes the numbers of a run that was never interrupted."""
    import os
    import signal
    import subprocess
    import sys
    import time

    args = ["-m", "ikmo.cli", "eval", "--full", "--data", str(data), "--model", str(model), "--evaluator", str(evaluator_dir),
            "--motions", "4", "--ablation", "none", "--steps", "2", "--threads", "1", "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAYON_NUM_THREADS": "1"}
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, *args, "--out", str(killed)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while time.time() < deadline and not list((killed / "shards").glob("*/ours-*.npz")):
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "results.json").exists()
    for out in (killed, tmp_path / "whole"):
        done = subprocess.run([sys.executable, *args, "--out", str(out)], env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
    a = json.loads((killed / "results.json").read_text())
    b = json.loads((tmp_path / "whole" / "results.json").read_text())
    assert a["timing"]["resumed_shards"] >= 1 and b["timing"]["resumed_shards"] == 0
    assert a["protocol"]["name"] == "full" and a["protocol"]["levels"] == ["1", "2", "5", "25%", "100%", "every10"]
    assert [r["metrics"] for r in a["rows"]] == [r["metrics"] for r in b["rows"]]


def test_a_base_alone_gives_the_no_controlnet_row_of_the_checkpoint_built_on_it(data, model, evaluator) -> None:
    """A base checkpoint (no ControlNet) evaluates the rows that do not use one, with the numbers
    the control checkpoint trained on that base gives for them: a new base can be compared
    before a ControlNet is trained on it."""
    base = model.parent.parent / "base" / "final"
    proto = EvalProtocol(name="t", motions=3, levels=("1",), seeds=1, steps=2, guidance=FAST, mm_motions=0, mm_level="1")
    methods = select_methods(["no-controlnet"], False)
    alone = evaluate(base, data, methods, proto, evaluator, progress=False, log=lambda m: None)
    built = evaluate(model, data, methods, proto, evaluator, progress=False, log=lambda m: None)
    rows = {r["method"]: r["metrics"] for r in alone["rows"]}
    assert "no-controlnet" in rows and not alone["skipped"]
    assert rows == {r["method"]: r["metrics"] for r in built["rows"]}


def test_the_code_fingerprint_follows_the_generation_code_only(tmp_path) -> None:
    from ikmo.eval.shards import code_fingerprint

    pkg = tmp_path / "ikmo"
    for rel in ("finish.py", "eval/records.py", "eval/report.py", "train/loop.py", "generate_cli.py"):
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(f"# {rel}\n")
    first = code_fingerprint(pkg)
    for rel in ("eval/report.py", "train/loop.py", "generate_cli.py"):  # presentation, training, a command line
        (pkg / rel).write_text("# edited\n")
        assert code_fingerprint(pkg) == first, rel
    for rel in ("finish.py", "eval/records.py"):  # a finishing step, a metric
        (pkg / rel).write_text("# edited\n")
        changed = code_fingerprint(pkg)
        assert changed != first, rel
        first = changed
