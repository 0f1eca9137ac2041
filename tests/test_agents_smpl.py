"""SMPL-parameter keyframes through smplx, against an independent forward kinematics (scipy).

SMPL itself is licensed per user, so the test builds a small model file with the SMPL layout
(24 joints, the 6890-vertex topology smplx expects) whose rest joints are a HumanML3D pose and
whose vertices sit on the joints; smplx's blend skinning must then move the joints exactly as a
plain rotation chain does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("smplx", reason="needs smplx (pip install 'ikmo[smpl]')")

from ikmo.agents import geometry as g
from ikmo.agents.estimators import SmplPoseEstimator, finish_pose, upright
from ikmo.errors import MissingResourceError, SpecError
from tests.smpl_fixtures import smpl_fk, write_fake_smpl


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    path = tmp_path_factory.mktemp("smpl") / "SMPL_NEUTRAL.npz"
    return path, write_fake_smpl(path)


def test_smpl_parameters_give_the_posed_joints(model_file: tuple[Path, np.ndarray]) -> None:
    path, rest = model_file
    rng = np.random.default_rng(0)
    body_pose = rng.normal(0, 0.3, (23, 3))
    global_orient = np.array([np.pi, 0.0, 0.0]) + rng.normal(0, 0.05, 3)  # camera frame: upside down, as regressors output
    est = SmplPoseEstimator(path, camera_frame=True)
    joints = est.joints({"global_orient": global_orient, "body_pose": body_pose.reshape(-1), "betas": np.zeros(10)})
    ref = smpl_fk(rest, global_orient, body_pose)[:22]
    np.testing.assert_allclose(joints - joints[0], ref - ref[0], atol=1e-4)

    out = est.estimate({"global_orient": global_orient, "body_pose": body_pose}).pose
    expected = (ref - ref[0]) * np.array([1.0, -1.0, -1.0])  # the paper's (x, −y, −z)
    expected = finish_pose(upright(g.assemble_from_directions(g.bone_directions(expected)), feet_visible=True)[0])
    np.testing.assert_allclose(out, expected, atol=1e-4)
    np.testing.assert_allclose(g.bone_lengths(out.astype(np.float64)), g.target_bone_lengths(), atol=1e-5)
    assert out[15, 1] > out[0, 1]  # head above pelvis after the axis flip


def test_smpl_parameter_files_and_errors(model_file: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, _ = model_file
    params = tmp_path / "params.npz"
    np.savez(params, global_orient=np.array([np.pi, 0, 0]), body_pose=np.zeros((23, 3, 3)) + np.eye(3), betas=np.zeros(10))
    from ikmo.agents.keyframes import load_pose

    pose = load_pose(params, smpl_model=path)
    assert pose.shape == (22, 3) and pose[15, 1] > 1.3
    with pytest.raises(MissingResourceError, match="SMPL model file not found"):
        SmplPoseEstimator(tmp_path / "nowhere")
    bad = tmp_path / "bad.npz"
    np.savez(bad, global_orient=np.zeros(3))
    with pytest.raises(SpecError, match="body_pose"):
        SmplPoseEstimator(path).estimate(bad)


def test_smpl_export_reproduces_the_motion_through_smplx(model_file: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    """Parameters written by ``ikmo export --smpl``, played by smplx (SMPL's own skinning): a
    motion made on the model's skeleton comes back exactly; the Z-up (AMASS) variant too."""
    import torch

    from ikmo.export.smpl import write_smpl

    path, rest = model_file
    rng = np.random.default_rng(3)
    frames = [smpl_fk(rest, rng.normal(0, 0.4, 3), rng.normal(0, 0.3, 69) * np.repeat(np.arange(23) < 21, 3))[:22] for _ in range(6)]
    joints = np.stack(frames) + np.array([0.5, 0.0, -1.0])
    est = SmplPoseEstimator(path, camera_frame=False)
    for up in ("y", "z"):
        params = write_smpl(joints, tmp_path / f"m_{up}.npz", model=path, up=up)
        with np.load(tmp_path / f"m_{up}.npz", allow_pickle=False) as z:
            assert z["poses"].shape == (6, 72) and z["trans"].shape == (6, 3) and float(z["mocap_framerate"]) == 20.0
        model = est._load()
        with torch.no_grad():
            out = model(global_orient=torch.as_tensor(params["poses"][:, :3]), body_pose=torch.as_tensor(params["poses"][:, 3:]),
                        betas=torch.zeros(6, 10), transl=torch.as_tensor(params["trans"]))  # fmt: skip
        played = out.joints[:, :22].numpy()
        want = joints if up == "y" else joints @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T
        np.testing.assert_allclose(played, want, atol=2e-4)
    bad = tmp_path / "bad.npz"
    np.savez(bad, v_template=np.zeros((3, 3)))
    with pytest.raises(SpecError, match="not an SMPL model file"):
        write_smpl(joints, tmp_path / "x.npz", model=bad)
    assert not (tmp_path / "x.npz").exists()
