"""Training: runs, checkpoints, identical results after resuming, DDP with two processes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ikmo.errors import CheckpointError
from ikmo.model.checkpoint import Checkpoint
from ikmo.train import load_train_config, train
from ikmo.train.config import ConfigError
from tests.model_fixtures import make_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("ds"), n=16, frames=48)


def _cfg(data: Path, out: Path, **kw):
    base = dict(task="base", data=str(data), out=str(out), preset="tiny", steps=8, batch_size=4, num_workers=0, save_every=4, log_every=2, warmup=2)
    base.update(kw)
    return load_train_config(None, **base)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    ckpt = Checkpoint.load(path)
    out = {f"d.{k}": v for k, v in ckpt.denoiser.state_dict().items()}
    if ckpt.controlnet is not None:
        out.update({f"c.{k}": v for k, v in ckpt.controlnet.state_dict().items()})
    return out


def test_base_training_writes_checkpoint_log_and_plot(dataset, tmp_path) -> None:
    result = train(_cfg(dataset, tmp_path / "run"), progress=False)
    assert (result.final / "model.safetensors").is_file()
    assert (tmp_path / "run" / "log.csv").read_text().count("\n") == 1 + 4
    assert (tmp_path / "run" / "loss.png").stat().st_size > 1000
    assert Checkpoint.load(result.final).kind == "base"


def test_a_non_finite_step_is_skipped_and_a_run_of_them_stops_with_finite_weights(dataset, tmp_path, monkeypatch) -> None:
    """One step whose loss is NaN makes no update (the weights stay finite, the log counts it);
    ten in a row stop the run with an error, and the state it saved before is finite."""
    import csv

    from ikmo.errors import NonFiniteError
    from ikmo.train import loop

    real_mse, calls, poisoned = loop._masked_mse, [0], set()

    def mse(*args, **kwargs):
        calls[0] += 1
        value = real_mse(*args, **kwargs)
        return value * float("nan") if calls[0] in poisoned else value

    monkeypatch.setattr(loop, "_masked_mse", mse)
    poisoned.add(3)
    result = train(_cfg(dataset, tmp_path / "one"), progress=False)
    assert all(torch.isfinite(v).all() for v in _weights(result.final).values())
    with (tmp_path / "one" / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["skipped_steps"]) for r in rows] == [0, 1, 1, 1]
    calls[0] = 0
    poisoned.clear()
    poisoned.update(range(5, 100))
    with pytest.raises(NonFiniteError, match="10 steps in a row up to step 13"):
        train(_cfg(dataset, tmp_path / "many", steps=20), progress=False)
    assert all(torch.isfinite(v).all() for v in _weights(tmp_path / "many" / "last").values())


def test_resume_gives_identical_weights(dataset, tmp_path) -> None:
    straight = train(_cfg(dataset, tmp_path / "a", steps=8, num_workers=2), progress=False)
    cut = train(_cfg(dataset, tmp_path / "b", steps=8, stop_at=4), progress=False)  # "interrupted" after 4 steps
    assert cut.stopped_at == 4 and not (tmp_path / "b" / "final").exists()
    resumed = train(_cfg(dataset, tmp_path / "b", steps=8), progress=False)
    a, b = _weights(straight.final), _weights(resumed.final)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_budgeted_run_resumed_to_the_end_gives_the_uninterrupted_weights(dataset, tmp_path) -> None:
    from ikmo.train.config import parse_duration

    assert [parse_duration(t) for t in ("2h", "90m", "1h30m", "45s", "12")] == [7200, 5400, 5400, 45, 12]
    with pytest.raises(ConfigError, match="duration like 2h"):
        parse_duration("two hours")
    straight = train(_cfg(dataset, tmp_path / "a", steps=6), progress=False)
    cut = train(_cfg(dataset, tmp_path / "b", steps=6, budget=1e-9), progress=False)  # spent after the first step
    assert cut.stopped_at == 1 and not (tmp_path / "b" / "final").exists()
    again = train(_cfg(dataset, tmp_path / "b", steps=6, budget=1e-9), progress=False)  # each run makes one more step
    assert again.stopped_at == 2
    resumed = train(_cfg(dataset, tmp_path / "b", steps=6), progress=False)
    assert resumed.stopped_at is None
    a, b = _weights(straight.final), _weights(resumed.final)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_control_training_on_a_base(dataset, tmp_path) -> None:
    base = train(_cfg(dataset, tmp_path / "base"), progress=False)
    ctrl = train(_cfg(dataset, tmp_path / "ctrl", task="control", base=str(base.final), steps=4), progress=False)
    ckpt = Checkpoint.load(ctrl.final)
    assert ckpt.kind == "ikmo"
    # The frozen base is stored unchanged next to the trained ControlNet.
    before = Checkpoint.load(base.final).denoiser.state_dict()
    assert all(torch.equal(before[k], v) for k, v in ckpt.denoiser.state_dict().items())
    # ... and the ControlNet learned something (its zero layers moved).
    assert any(p.abs().sum() > 0 for p in ckpt.controlnet.zero_out.parameters())


@pytest.mark.parametrize("train_copy", [True, False])
def test_the_controlnet_trains_its_copy_and_logs_diagnostics(dataset, tmp_path, train_copy) -> None:
    """The copy of the encoder is trainable (it once was copied frozen from the frozen base);
    the diagnostics log its gradient and the probe's pelvis ratios."""
    import csv

    base = train(_cfg(dataset, tmp_path / "base"), progress=False)
    control = {"mode": "dual", "train_copy": train_copy}
    run = train(_cfg(dataset, tmp_path / "ctrl", task="control", base=str(base.final), steps=4, diagnostics=True, control=control),
                progress=False)  # fmt: skip
    ckpt = Checkpoint.load(run.final)
    copied = ckpt.controlnet.layers.state_dict()
    original = Checkpoint.load(base.final).denoiser.layers.state_dict()
    moved = any(not torch.equal(copied[k], original[k]) for k in original)
    assert moved == train_copy
    with (tmp_path / "ctrl" / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {"grad_copy", "grad_encoder_out", "grad_zero_out", "w_zero_out", "pelvis_ratio_t900", "pelvis_ratio_t100"} <= set(rows[0])
    assert (float(rows[-1]["grad_copy"]) > 0) == train_copy
    assert all(float(r["pelvis_ratio_t500"]) > 0 for r in rows)


def test_the_position_loss_root_weight_and_path_velocity_train_and_are_logged(dataset, tmp_path) -> None:
    """The control task's options of the model issue's experiments: the position loss on the
    predicted x0 is logged per term, and a Trajectory Encoder reading the path's velocity loads back."""
    import csv

    base = train(_cfg(dataset, tmp_path / "base"), progress=False)
    control = {"mode": "dual", "traj_velocity": True}
    run = train(_cfg(dataset, tmp_path / "ctrl", task="control", base=str(base.final), steps=4, control=control,
                     traj_loss=1.0, pose_loss=0.5, keyframe_kink_loss=10.0, root_loss_weight=20.0),
                progress=False)  # fmt: skip
    with (tmp_path / "ctrl" / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert all(float(r["loss_traj"]) > 0 and float(r["loss_pose"]) >= 0 and float(r["loss_keyframe_kink"]) >= 0 for r in rows)
    ckpt = Checkpoint.load(run.final)
    assert ckpt.control_cfg.traj_velocity and ckpt.controlnet.traj_encoder.net[0].in_features == 8
    with pytest.raises(ConfigError, match="root_loss_weight"):
        _cfg(dataset, tmp_path / "x", root_loss_weight=-1.0)
    with pytest.raises(ConfigError, match="keyframe_kink_frame: expected one of pelvis, world, got 'hips'"):
        _cfg(dataset, tmp_path / "x", keyframe_kink_frame="hips")


def test_the_path_through_sparse_points_is_linear_between_and_held_outside() -> None:
    from ikmo.control import interpolate_path

    points = torch.zeros(1, 7, 3)
    points[0, 2, 0], points[0, 5, 0] = 2.0, 5.0
    mask = torch.zeros(1, 7, dtype=torch.bool)
    mask[0, [2, 5]] = True
    path, gap = interpolate_path(points, mask)
    assert path[0, :, 0].tolist() == [2, 2, 2, 3, 4, 5, 5]
    assert gap[0].tolist() == [2, 1, 0, 1, 1, 0, 1]
    path, gap = interpolate_path(points, torch.zeros_like(mask))
    assert path.abs().sum() == 0 and gap.min() == 7


def test_control_task_without_a_base_is_an_error(dataset, tmp_path) -> None:
    with pytest.raises(ConfigError, match="--base"):
        train(_cfg(dataset, tmp_path / "x", task="control"), progress=False)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        train(_cfg(dataset, tmp_path / "x", task="control", base=str(tmp_path / "missing")), progress=False)


def test_config_files_and_bad_options(tmp_path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("task: base\nsteps: 5\nbatch_size: 2\n")
    assert load_train_config(f, lr=3e-4).lr == 3e-4
    f.write_text("stepz: 5\n")
    with pytest.raises(ConfigError, match="stepz"):
        load_train_config(f)
    t = tmp_path / "c.toml"
    t.write_text('task = "control"\nbase = "x"\n')
    assert load_train_config(t).task == "control"
    with pytest.raises(ConfigError, match="task"):
        load_train_config(None, task="finetune")


def test_a_config_extends_another_and_says_only_what_changes(tmp_path) -> None:
    (tmp_path / "recipes").mkdir()
    parent = tmp_path / "recipes" / "parent.yaml"
    parent.write_text("task: control\nbase: x\nsteps: 100\nlr: 0.0002\ncontrol: {mode: dual, pose_rotation_deg: 15.0}\n")
    child = tmp_path / "child.yaml"
    child.write_text("extends: recipes/parent.yaml\nseed: 3\ncontrol: {pose_rotation_deg: 0.0}\n")  # relative to the file
    grandchild = tmp_path / "grandchild.toml"
    grandchild.write_text('extends = "child.yaml"\nsteps = 7\n')
    cfg = load_train_config(grandchild)
    assert (cfg.task, cfg.steps, cfg.lr, cfg.seed) == ("control", 7, 2e-4, 3)
    assert cfg.control == {"mode": "dual", "pose_rotation_deg": 0.0}  # a mapping is merged key by key
    assert load_train_config(child, seed=5).seed == 5  # flags still win
    child.write_text("extends: child.yaml\n")
    with pytest.raises(ConfigError, match=r"makes a cycle: child\.yaml -> child\.yaml"):
        load_train_config(child)
    child.write_text("extends: [recipes/parent.yaml]\n")
    with pytest.raises(ConfigError, match="extends: expected the path of another config file"):
        load_train_config(child)
    child.write_text("extends: recipes/missing.yaml\n")
    with pytest.raises(ConfigError, match=r"missing\.yaml: no such config file"):
        load_train_config(child)
    child.write_text("extends: recipes/parent.yaml\nlrr: 1\n")
    with pytest.raises(ConfigError, match=r"child.yaml: unknown option\(s\) \['lrr'\]"):
        load_train_config(child)


@pytest.mark.slow
def test_ddp_with_two_cpu_processes(dataset, tmp_path) -> None:
    out = tmp_path / "ddp"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
        "-m", "ikmo.cli", "train", "base", "--data", str(dataset), "--out", str(out), "--preset", "tiny",
        "--steps", "4", "--batch-size", "8", "--num-workers", "0", "--device", "cpu", "--save-every", "2",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "all 2 ranks in sync" in proc.stdout
    assert Checkpoint.load(out / "final").kind == "base"


@pytest.fixture(scope="module")
def control_runs(dataset, tmp_path_factory) -> dict:
    """A tiny base with a dual and a single ControlNet on it, and a dual one on another base."""
    root = tmp_path_factory.mktemp("control_runs")
    base = train(_cfg(dataset, root / "base"), progress=False)
    other_base = train(_cfg(dataset, root / "base2", seed=5), progress=False)
    control = lambda name, on, **kw: train(  # noqa: E731
        _cfg(dataset, root / name, task="control", base=str(on.final), steps=2, **kw), progress=False
    )
    return {"base": base, "dual": control("dual", base), "single": control("single", base, control={"mode": "single"}),
            "foreign": control("foreign", other_base)}


def test_checkpoint_variants_share_the_base(control_runs, tmp_path) -> None:
    import shutil

    single, foreign = control_runs["single"], control_runs["foreign"]
    dual = control_runs["dual"]
    shutil.copytree(dual.final, tmp_path / "dual")
    dual_final = tmp_path / "dual"
    main = Checkpoint.load(dual_final)
    main.add_variant(dual_final, "single", Checkpoint.load(single.final))
    assert Checkpoint.variants(dual_final) == ["single"]
    loaded = Checkpoint.load(dual_final, variant="single")
    assert loaded.control_cfg.mode == "single"
    assert all(torch.equal(a, b) for a, b in zip(loaded.controlnet.state_dict().values(), Checkpoint.load(single.final).controlnet.state_dict().values(), strict=True))
    with pytest.raises(CheckpointError, match="no variant 'nope'"):
        Checkpoint.load(dual_final, variant="nope")
    with pytest.raises(CheckpointError, match="another base"):
        main.add_variant(dual_final, "foreign", Checkpoint.load(foreign.final))


def test_assemble_replaces_the_main_model_and_keeps_the_stored_variants(dataset, control_runs, tmp_path) -> None:
    from safetensors.torch import load_file
    from typer.testing import CliRunner

    from ikmo.cli import app

    old, single, foreign = control_runs["dual"], control_runs["single"], control_runs["foreign"]
    base = control_runs["base"]
    new = train(_cfg(dataset, tmp_path / "new", task="control", base=str(base.final), steps=3, seed=7), progress=False)
    shipped = tmp_path / "shipped"
    runner = CliRunner()
    first = runner.invoke(app, ["train", "assemble", str(old.final), "-o", str(shipped), "--variant", f"single={single.final}"])
    assert first.exit_code == 0, first.output
    stored_single = load_file(str(shipped / "variants" / "single" / "model.safetensors"))
    stored_record = (shipped / "variants" / "single" / "config.json").read_bytes()
    second = runner.invoke(app, ["train", "assemble", str(new.final), "-o", str(shipped), "--keep-variants"])
    assert second.exit_code == 0, second.output
    assert "variants: single" in second.output
    assert Checkpoint.variants(shipped) == ["single"]
    assert Checkpoint.load(shipped).meta["step"] == 3  # the new main model
    kept = load_file(str(shipped / "variants" / "single" / "model.safetensors"))
    assert kept.keys() == stored_single.keys() and all(torch.equal(kept[k], stored_single[k]) for k in kept)
    assert (shipped / "variants" / "single" / "config.json").read_bytes() == stored_record  # its own record, verbatim
    loaded = Checkpoint.load(shipped, variant="single")
    assert loaded.control_cfg.mode == "single" and loaded.meta["variant_meta"]["step"] == 2
    refused = runner.invoke(app, ["train", "assemble", str(foreign.final), "-o", str(shipped), "--keep-variants"])
    assert refused.exit_code == 2 and "another base" in refused.output.replace("\n", " ")
    assert Checkpoint.load(shipped).meta["step"] == 3 and Checkpoint.variants(shipped) == ["single"]  # nothing lost
    # A variant that fails its base check half-way leaves the old package whole, too.
    half_way = runner.invoke(app, ["train", "assemble", str(old.final), "-o", str(shipped), "--keep-variants",
                                   "--variant", f"foreign={foreign.final}"])  # fmt: skip
    assert half_way.exit_code == 2 and "another base" in half_way.output.replace("\n", " ")
    assert Checkpoint.load(shipped).meta["step"] == 3 and Checkpoint.variants(shipped) == ["single"]
    assert not list(tmp_path.glob(".shipped*"))  # no staging folder left behind
    without = runner.invoke(app, ["train", "assemble", str(new.final), "-o", str(shipped)])
    assert without.exit_code == 0 and Checkpoint.variants(shipped) == []


REPO = Path(__file__).resolve().parents[1]
RECIPE_KEYS = ("steps", "batch_size", "lr", "head_lr_mult", "root_loss_weight", "traj_loss", "pose_loss", "warmup",
               "lr_schedule", "seed", "task", "drift_augment", "keyframe_kink_loss",
               "keyframe_kink_frame")


@pytest.mark.parametrize("path", sorted((REPO / "configs").rglob("*.yaml")), ids=lambda p: str(p.relative_to(REPO)))
def test_every_config_in_the_repo_loads(path: Path) -> None:
    assert load_train_config(path).task in ("base", "control")


@pytest.mark.parametrize(("recipe_name", "stored"), [("control_dual", "."), ("control_single", "variants/single"),
                                                     ("control_norot", "variants/no-rotation")])  # fmt: skip
def test_the_default_recipes_are_what_trained_the_shipped_controlnets(recipe_name: str, stored: str) -> None:
    """configs/default/ is documented as the shipped model's recipe: each stored ControlNet's own
    training record must agree with its config, step for step."""
    import dataclasses
    import json

    from ikmo.model.config import ControlConfig
    from ikmo.train.config import TrainConfig

    recipe = load_train_config(REPO / "configs" / "default" / f"{recipe_name}.yaml")
    meta = json.loads((REPO / "python" / "ikmo" / "assets" / "default" / stored / "config.json").read_text())["meta"]
    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}  # what a record from before a key existed had
    record = {k: meta["train"].get(k, defaults[k]) for k in RECIPE_KEYS}
    trained = load_train_config(None, **record, control=meta["train"]["control"], base="x")
    assert {k: getattr(trained, k) for k in RECIPE_KEYS} == {k: getattr(recipe, k) for k in RECIPE_KEYS}
    assert ControlConfig.from_dict(trained.control) == ControlConfig.from_dict(recipe.control)
    assert meta["step"] == (recipe.stop_at or recipe.steps)


def test_checkpoint_errors(dataset, tmp_path) -> None:
    base = train(_cfg(dataset, tmp_path / "base"), progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match=r"missing config\.json"):
        Checkpoint.load(tmp_path / "empty")
    import json

    cfg_path = base.final / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["model"]["latent_dim"] = 64
    cfg_path.write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="another architecture"):
        Checkpoint.load(base.final)


def test_feature_hints_and_the_output_skip_train_load_and_generate(dataset, tmp_path) -> None:
    """The model issue's ControlNet options end to end: trained (the zero outputs at their own
    learning rate), saved, loaded back by the pipeline and sampled under a trajectory."""
    from ikmo.control import Controls
    from ikmo.pipeline import GenerationOptions, IKMoPipeline

    base = train(_cfg(dataset, tmp_path / "base"), progress=False)
    control = {"mode": "dual", "feature_hint": True, "output_skip": True, "encoder_init": "default"}
    run = train(_cfg(dataset, tmp_path / "ctrl", task="control", base=str(base.final), steps=4, control=control,
                     head_lr_mult=20.0), progress=False)  # fmt: skip
    ckpt = Checkpoint.load(run.final)
    assert ckpt.control_cfg.feature_hint and ckpt.control_cfg.output_skip
    assert any(p.abs().sum() > 0 for p in ckpt.controlnet.skip.parameters())
    pipe = IKMoPipeline.from_pretrained(run.final)
    t = 40
    traj = torch.zeros(1, t, 3)
    traj[0, :, 2] = torch.linspace(0, 2, t)
    traj[0, :, 1] = 0.9
    mask = torch.zeros(1, t, dtype=torch.bool)
    mask[0, ::8] = True
    controls = Controls(traj * mask[..., None], mask, torch.zeros(1, t, 22, 3), torch.zeros(1, t, dtype=torch.bool))
    out = pipe.generate(["a person walks forward"], [t], controls, GenerationOptions(steps=3, progress=False))
    assert torch.isfinite(torch.as_tensor(out.joints)).all()
    with pytest.raises(ConfigError, match="head_lr_mult"):
        _cfg(dataset, tmp_path / "x", head_lr_mult=0.0)
