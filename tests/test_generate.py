"""``ikmo generate`` end to end on a tiny trained model: outputs obey their controls, and bad
input gives a clear error, a non-zero exit and no output file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app
from ikmo.motion_file import MotionFile
from ikmo.train import load_train_config, train
from tests.model_fixtures import make_dataset

runner = CliRunner()


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("gen")
    data = make_dataset(root / "data", n=16, frames=64)
    common = dict(data=str(data), preset="tiny", batch_size=4, num_workers=0, save_every=10, log_every=5, warmup=2)
    base = train(load_train_config(None, task="base", out=str(root / "base"), steps=10, **common), progress=False)
    ctrl = train(load_train_config(None, task="control", out=str(root / "ctrl"), base=str(base.final), steps=10, **common), progress=False)
    return ctrl.final


def _run(*args: str):
    return runner.invoke(app, ["generate", "--quiet", *args])


def test_generate_obeys_trajectory_and_keyframe(tiny_model, tmp_path) -> None:
    out = tmp_path / "walk.npz"
    res = _run("--text", "a person walks forward then stands", "--trajectory", "line:length=2;hold", "--length", "60",
               "--keyframe", "pose:t-pose@40", "--model", str(tiny_model), "--steps", "20", "-o", str(out), "--bvh", str(tmp_path / "walk.bvh"))
    assert res.exit_code == 0, res.output
    m = MotionFile.load(out)
    assert m.joints.shape == (60, 22, 3)
    assert m.traj_mask.any() and m.pose_mask[40]
    err = np.linalg.norm(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask], axis=-1)
    assert err.mean() < 0.05, err
    pose_err = np.linalg.norm((m.joints[40] - m.joints[40, :1]) - (m.poses[40] - m.poses[40, :1]), axis=-1).mean()
    assert pose_err < 0.08
    assert (tmp_path / "walk.bvh").read_text().startswith("HIERARCHY")
    assert json.loads(json.dumps(m.meta))["steps"] == 20
    assert m.meta["foot_cleanup"] is True
    assert m.meta["foot_plant"]["iters"] > 0


def test_foot_planting_moves_only_the_legs(tiny_model, tmp_path) -> None:
    from dataclasses import replace

    from ikmo.diffusion.foot_plant import leg_chains
    from ikmo.generate import load_pipeline
    from ikmo.pipeline import GenerationOptions

    pipe = load_pipeline(tiny_model, None)
    opts = GenerationOptions(steps=5, seed=3, progress=False)
    planted = pipe.generate(["a person walks"], [40], options=opts)
    plain = pipe.generate(["a person walks"], [40], options=replace(opts, foot_plant=None))
    legs = {j for c in leg_chains(pipe.skeleton) for j in c[1:]}
    others = [j for j in range(pipe.skeleton.n_joints) if j not in legs]
    np.testing.assert_allclose(planted.joints[:, :, others], plain.joints[:, :, others], atol=1e-5)
    res = _run("--text", "a person waves", "--length", "30", "--model", str(tiny_model), "--steps", "3", "--no-foot-plant",
               "-o", str(tmp_path / "noplant.npz"))
    assert res.exit_code == 0, res.output
    assert MotionFile.load(tmp_path / "noplant.npz").meta["foot_plant"] is None


def test_generate_writes_numbered_samples(tiny_model, tmp_path) -> None:
    res = _run("--text", "a person waves", "--length", "40", "--model", str(tiny_model), "--steps", "5", "-n", "2", "-o", str(tmp_path / "w.npz"))
    assert res.exit_code == 0, res.output
    a, b = MotionFile.load(tmp_path / "w_0.npz"), MotionFile.load(tmp_path / "w_1.npz")
    assert not np.allclose(a.joints, b.joints)  # different seeds


def _spec(tmp_path: Path, **changes) -> Path:
    spec = {"prompt": "a person walks", "length": 40, "keyframes": [], "trajectory": None}
    spec.update(changes)
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"keyframes": [{"frame": 55, "pose": [[0.0, 0.9, 0.0]] * 22}]}, "frame"),
        ({"keyframes": [{"frame": 5, "pose": [[0.0, 0.9, 0.0]] * 21}]}, "22"),
        ({"trajectory": {"kind": "dense", "points": [[0.0, 0.9, 0.0]] * 20 + [[30.0, 0.9, 0.0]] * 20}}, "m/s"),
    ],
)
def test_bad_specs_fail_cleanly(tiny_model, tmp_path, changes, message) -> None:
    out = tmp_path / "bad.npz"
    res = _run("--spec", str(_spec(tmp_path, **changes)), "--model", str(tiny_model), "-o", str(out))
    assert res.exit_code == 2
    assert message in res.output
    assert not out.exists()


def test_nan_pose_file_fails_cleanly(tiny_model, tmp_path) -> None:
    pose = np.zeros((22, 3), np.float32)
    pose[3, 1] = np.nan
    np.save(tmp_path / "p.npy", pose)
    out = tmp_path / "x.npz"
    res = _run("--text", "a person jumps", "--keyframe", f"{tmp_path / 'p.npy'}@10", "--model", str(tiny_model), "-o", str(out))
    assert res.exit_code == 2
    assert "NaN" in res.output or "finite" in res.output
    assert not out.exists()


def test_missing_and_foreign_checkpoints(tiny_model, tmp_path) -> None:
    out = tmp_path / "x.npz"
    res = _run("--text", "a person walks", "--model", str(tmp_path / "nowhere"), "-o", str(out))
    assert res.exit_code == 2
    assert "no such checkpoint" in res.output
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "config.json").write_text((tiny_model / "config.json").read_text().replace('"latent_dim": 32', '"latent_dim": 48'))
    (foreign / "model.safetensors").write_bytes((tiny_model / "model.safetensors").read_bytes())
    res = _run("--text", "a person walks", "--model", str(foreign), "-o", str(out))
    assert res.exit_code == 2
    assert "another architecture" in res.output
    assert not out.exists()


def test_errors_print_as_one_literal_line(capsys) -> None:
    from ikmo.errors import print_error

    print_error(ValueError(f"pose: expected [B, T, 22, 3] in {'/a/long/folder' * 20}/poses.npy, got [1, 5]"))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[B, T, 22, 3]" in err and err.startswith("error: "), err


def test_keyframes_join_a_spec_file(tiny_model, tmp_path) -> None:
    from ikmo.generate import build_spec

    build_spec("a person walks forward", trajectory="line:length=2", length=60).save(tmp_path / "walk.json")
    out = tmp_path / "walk.npz"
    res = _run("--spec", str(tmp_path / "walk.json"), "--keyframe", "pose:arms-up@30", "--model", str(tiny_model),
               "--steps", "5", "-o", str(out))
    assert res.exit_code == 0, res.output
    m = MotionFile.load(out)
    assert np.flatnonzero(m.pose_mask).tolist() == [30]
    assert m.meta["spec"]["keyframes"][0]["source"] == "pose:arms-up"
    # Placed on the path like `ikmo plan` does: its pelvis on the trajectory point of frame 30.
    assert np.abs(np.asarray(m.meta["spec"]["keyframes"][0]["pose"][0])[[0, 2]] - m.traj[30, [0, 2]]).max() < 1e-4


def test_quiet_generation_prints_nothing(tmp_path: Path) -> None:
    """`-q` in a fresh process: no progress bar of ours or of the text encoder's loader."""
    import subprocess
    import sys

    out = tmp_path / "q.npz"
    res = subprocess.run([sys.executable, "-m", "ikmo.cli", "generate", "-q", "--text", "a person walks", "--steps", "2",
                          "--length", "40", "-o", str(out)], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stdout == "" and res.stderr == "", (res.stdout, res.stderr)
    assert out.is_file()
