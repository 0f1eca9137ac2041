"""Property tests: round trips and rotation/translation equivariance (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ikmo import kinematics
from tests.kin_fixtures import random_motion

SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
seeds = st.integers(0, 2**31 - 1)


def _rot_y(angle: float) -> np.ndarray:
    return Rotation.from_euler("y", angle).as_matrix().astype(np.float32)


@SETTINGS
@given(seed=seeds, frames=st.integers(4, 80))
def test_features_joints_features_round_trip(seed: int, frames: int) -> None:
    rng = np.random.default_rng(seed)
    feats, normalised = kinematics.features_from_joints(random_motion(rng, frames), return_joints=True)
    joints = kinematics.recover_joints(feats)
    # Recovery gives back exactly the joints the features encode ...
    np.testing.assert_allclose(joints, normalised[:-1], atol=2e-4)
    # ... and processing those again and recovering gives the same joints: they already are
    # on the target skeleton, on the floor, at the origin and facing +Z. (The features
    # themselves differ slightly: processing drops a frame, and the heading is smoothed over
    # +-80 frames, so the root-frame dims rotate a little; joint positions do not. And the
    # floor is found again over the remaining frames, a uniform vertical shift.)
    again = kinematics.features_from_joints(joints)
    floor = joints[:, :, 1].min()
    expect = joints[:-1] - np.array([0.0, floor, 0.0], np.float32)
    np.testing.assert_allclose(kinematics.recover_joints(again), expect, atol=2e-4)
    np.testing.assert_allclose(again[:, 3], feats[:-1, 3] - floor, atol=1e-4)  # root height
    np.testing.assert_array_equal(again[:, 259:], feats[:-1, 259:])  # foot contacts


def test_real_motion_round_trip(shared) -> None:
    joints = np.load(shared / "reference/humanml3d/new_joints/012314.npy")
    feats = np.load(shared / "reference/humanml3d/new_joint_vecs/012314.npy")
    again = kinematics.features_from_joints(joints)
    # The original pipeline's own gap on this motion is about 0.013 (computed from AMASS joints).
    assert np.abs(again - feats[:-1]).max() < 0.02
    np.testing.assert_allclose(kinematics.recover_joints(again), joints[:-1], atol=2e-3)


@SETTINGS
@given(seed=seeds, angle=st.floats(-np.pi, np.pi), dx=st.floats(-5, 5), dz=st.floats(-5, 5))
def test_processing_is_invariant_to_where_and_which_way_the_motion_starts(seed, angle, dx, dz) -> None:
    joints = random_motion(np.random.default_rng(seed), 30)
    moved = joints @ _rot_y(angle).T + np.array([dx, 0.0, dz], np.float32)
    np.testing.assert_allclose(kinematics.features_from_joints(moved), kinematics.features_from_joints(joints), atol=2e-3)


@SETTINGS
@given(seed=seeds, angle=st.floats(-np.pi, np.pi), dx=st.floats(-3, 3), dy=st.floats(-1, 1), dz=st.floats(-3, 3))
def test_align_is_equivariant(seed, angle, dx, dy, dz) -> None:
    rng = np.random.default_rng(seed)
    gen = random_motion(rng, 12)
    pose = random_motion(rng, 12)
    traj = gen[:, 0] + rng.normal(0, 0.2, (12, 3)).astype(np.float32)
    pose_mask = rng.random(12) < 0.7
    traj_mask = rng.random(12) < 0.5
    r, t = _rot_y(angle), np.array([dx, dy, dz], np.float32)
    base = kinematics.align_pose(gen, pose, pose_mask, traj, traj_mask)
    # The pose may sit anywhere: Align must not care where it started.
    shifted_pose = pose @ r.T + np.array([7.0, 0.0, -3.0], np.float32)
    moved = kinematics.align_pose(gen @ r.T + t, shifted_pose, pose_mask, traj @ r.T + t, traj_mask)
    expect = base @ r.T + t
    # Off-trajectory frames keep the pose's own height, so vertical shifts apply only with a trajectory point.
    expect[~traj_mask] -= np.array([0, dy, 0], np.float32)
    np.testing.assert_allclose(moved[pose_mask], expect[pose_mask], atol=1e-4)


@SETTINGS
@given(seed=seeds, angle=st.floats(-np.pi, np.pi), dx=st.floats(-5, 5), dy=st.floats(-1, 1), dz=st.floats(-5, 5))
def test_control_errors_and_pose_dist_are_invariant(seed, angle, dx, dy, dz) -> None:
    rng = np.random.default_rng(seed)
    joints = np.stack([random_motion(rng, 40) for _ in range(3)])
    hint = joints + rng.normal(0, 0.3, joints.shape).astype(np.float32)
    mask = rng.random(joints.shape[:3]) < 0.2
    mask[:, 0, 0] = True
    pose_mask = rng.random(joints.shape[:2]) < 0.3
    pose_mask[:, 0] = True
    r, t = _rot_y(angle), np.array([dx, dy, dz], np.float32)
    base = kinematics.control_errors(joints, hint, mask)
    moved = kinematics.control_errors(joints @ r.T + t, hint @ r.T + t, mask)
    np.testing.assert_allclose(moved[:, 4], base[:, 4], atol=1e-5)
    assert np.all(moved[:, :2] == base[:, :2]) or np.abs(moved - base).max() < 1e-3
    d = kinematics.pose_dist(joints, hint, pose_mask)
    d_moved = kinematics.pose_dist(joints @ r.T + t, hint @ r.T - t, pose_mask)
    np.testing.assert_allclose(d_moved, d, atol=1e-5)


@SETTINGS
@given(seed=seeds, angle=st.floats(-np.pi, np.pi), dx=st.floats(-5, 5), dz=st.floats(-5, 5))
def test_skating_is_invariant_to_turning_and_moving_on_the_ground(seed, angle, dx, dz) -> None:
    rng = np.random.default_rng(seed)
    joints = np.stack([random_motion(rng, 60, walk=4.0) for _ in range(2)])
    joints[..., 1] -= joints[..., 1].min() - 0.01  # feet near the floor so skating can occur
    moved = joints @ _rot_y(angle).T + np.array([dx, 0.0, dz], np.float32)
    np.testing.assert_allclose(kinematics.skating_ratio(moved), kinematics.skating_ratio(joints), atol=1.0 / 59 + 1e-9)


def test_a_turn_through_180_degrees_recovers() -> None:
    """The reference's asin(y) of a wrong-hemisphere quaternion would add a wrong-way step here."""
    rng = np.random.default_rng(11)
    for _ in range(5):
        joints = random_motion(rng, 60)
        # Spin the whole motion about Y so its heading sweeps through ±180°.
        angles = np.linspace(0.8 * np.pi, 1.2 * np.pi, 60)
        spun = np.stack([j @ _rot_y(a).T for j, a in zip(joints - joints[:, :1] * [1, 0, 1], angles, strict=True)])
        spun += joints[:, :1] * [1, 0, 1]
        feats, normalised = kinematics.features_from_joints(spun.astype(np.float32), return_joints=True)
        np.testing.assert_allclose(kinematics.recover_joints(feats), normalised[:-1], atol=2e-4)
