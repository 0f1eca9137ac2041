"""``ikmo export``: the files it writes, and clear errors for bad arguments."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app
from ikmo.motion_file import MotionFile

runner = CliRunner()


@pytest.fixture
def motion_path(parity, tmp_path):
    joints = parity["real_joints"]
    mask = np.zeros(170, bool)
    mask[[30, 120]] = True
    path = tmp_path / "motion.npz"
    MotionFile(joints=joints, traj=joints[:, 0], traj_mask=np.ones(170, bool), poses=joints, pose_mask=mask, text="walks").save(path)
    return path


def test_export_writes_every_format(motion_path, tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["export", str(motion_path), "--bvh", str(out / "m.bvh"), "--glb", str(out / "m.glb"), "--png", str(out / "m.png")])
    assert result.exit_code == 0, result.output
    assert (out / "m.bvh").read_text().startswith("HIERARCHY")
    assert (out / "m.glb").read_bytes()[:4] == b"glTF"
    assert (out / "m.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "170 frames" in result.output
    max_cm = float(result.output.split("max ")[1].split(" cm")[0])
    assert max_cm < 1.0  # the symmetric rest pose: within a centimetre of the motion
    assert sorted(p.name for p in out.iterdir()) == ["m.bvh", "m.glb", "m.png"]  # no temporary files left


def test_export_on_a_named_rig_and_fbx(motion_path, tmp_path):
    import importlib.util

    args = ["export", str(motion_path), "--rig", "ue5", "--bvh", str(tmp_path / "u.bvh")]
    if importlib.util.find_spec("bpy") is not None:
        args += ["--fbx", str(tmp_path / "u.fbx")]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "ROOT pelvis" in (tmp_path / "u.bvh").read_text() and "JOINT thigh_l" in (tmp_path / "u.bvh").read_text()
    if "--fbx" in args:
        assert (tmp_path / "u.fbx").read_bytes()[:18] == b"Kaydara FBX Binary"
    bad = runner.invoke(app, ["export", str(motion_path), "--rig", "maya", "--bvh", str(tmp_path / "x.bvh")])
    assert bad.exit_code != 0 and "mixamo" in bad.output and not (tmp_path / "x.bvh").exists()


def test_export_accepts_a_joints_array(parity, tmp_path):
    src = tmp_path / "joints.npy"
    np.save(src, parity["real_joints"])
    result = runner.invoke(app, ["export", str(src), "--bvh", str(tmp_path / "j.bvh"), "--lengths", "first"])
    assert result.exit_code == 0, result.output
    assert "Frames: 170" in (tmp_path / "j.bvh").read_text()


def test_export_errors_are_clear(motion_path, tmp_path):
    result = runner.invoke(app, ["export", str(motion_path)])
    assert result.exit_code != 0
    assert "--bvh" in result.output
    result = runner.invoke(app, ["export", str(tmp_path / "missing.npz"), "--bvh", str(tmp_path / "x.bvh")])
    assert result.exit_code == 2
    assert "missing.npz" in result.output
    assert "no such" in result.output
    np.save(tmp_path / "flat.npy", np.zeros((5, 66)))
    result = runner.invoke(app, ["export", str(tmp_path / "flat.npy"), "--glb", str(tmp_path / "x.glb")])
    assert result.exit_code == 2
    assert "[T, J, 3]" in result.output
    result = runner.invoke(app, ["export", str(motion_path), "--bvh", str(tmp_path / "x.bvh"), "--lengths", "median"])
    assert result.exit_code != 0
    assert "median" in result.output
    assert not (tmp_path / "x.bvh").exists()
    assert not (tmp_path / "x.glb").exists()


def test_smpl_export_without_a_model_writes_nothing(motion_path, tmp_path):
    result = runner.invoke(app, ["export", str(motion_path), "--bvh", str(tmp_path / "m.bvh"), "--smpl", str(tmp_path / "s.npz"),
                                 "--smpl-model", str(tmp_path / "nowhere")])  # fmt: skip
    assert result.exit_code == 2 and "SMPL model file not found" in result.output
    assert not (tmp_path / "m.bvh").exists() and not (tmp_path / "s.npz").exists()
