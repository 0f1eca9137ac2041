"""SMPL-parameter keyframes through smplx, against an independent forward kinematics (scipy).

SMPL itself is licensed per user, so the test builds a small model file with the SMPL layout
(24 joints, the 6890-vertex topology smplx expects) whose rest joints are a HumanML3D pose and
whose vertices sit on the joints; smplx's blend skinning must then move the joints exactly as a
plain rotation chain does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("smplx", reason="needs smplx (pip install 'ikmo[smpl]')")

from ikmo.agents import geometry as g
from ikmo.agents.estimators import SmplPoseEstimator, finish_pose, upright
from ikmo.agents.poses import library_pose
from ikmo.errors import MissingResourceError, SpecError
from ikmo.skeleton import HUMANML3D

PARENTS = [*HUMANML3D.parents, 20, 21]  # SMPL's 24: hands hang off the wrists


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    rest = np.zeros((24, 3))
    rest[:22] = library_pose("t-pose")
    rest[22] = rest[20] + [0.08, 0, 0]
    rest[23] = rest[21] - [0.08, 0, 0]
    V = 6890
    v = np.zeros((V, 3))
    v[:24] = rest
    weights = np.zeros((V, 24))
    weights[np.arange(24), np.arange(24)] = 1
    weights[24:, 0] = 1
    reg = np.zeros((24, V))
    reg[np.arange(24), np.arange(24)] = 1
    path = tmp_path_factory.mktemp("smpl") / "SMPL_NEUTRAL.npz"
    np.savez(
        path, v_template=v, shapedirs=np.zeros((V, 3, 10)), posedirs=np.zeros((V, 3, 207)), J_regressor=reg,
        weights=weights, kintree_table=np.array([[4294967295, *PARENTS[1:]], list(range(24))]), f=np.array([[0, 1, 2]]),
    )  # fmt: skip
    return path, rest


def _fk(rest: np.ndarray, global_orient: np.ndarray, body_pose: np.ndarray) -> np.ndarray:
    rots = [Rotation.from_rotvec(global_orient)] + [Rotation.from_rotvec(r) for r in body_pose.reshape(23, 3)]
    world = [rots[0]]
    out = np.zeros((24, 3))
    out[0] = rest[0]
    for j in range(1, 24):
        p = PARENTS[j]
        world.append(world[p] * rots[j])
        out[j] = out[p] + world[p].apply(rest[j] - rest[p])
    return out


def test_smpl_parameters_give_the_posed_joints(model_file: tuple[Path, np.ndarray]) -> None:
    path, rest = model_file
    rng = np.random.default_rng(0)
    body_pose = rng.normal(0, 0.3, (23, 3))
    global_orient = np.array([np.pi, 0.0, 0.0]) + rng.normal(0, 0.05, 3)  # camera frame: upside down, as regressors output
    est = SmplPoseEstimator(path, camera_frame=True)
    joints = est.joints({"global_orient": global_orient, "body_pose": body_pose.reshape(-1), "betas": np.zeros(10)})
    ref = _fk(rest, global_orient, body_pose)[:22]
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
