"""Foot clean-up: planted feet stop sliding, bones keep their lengths, the pelvis never moves;
the legs' smoothing after it lowers their jerk and keeps all of that; no foot is left under
the floor, on any frame but a fixed one."""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from ikmo import kinematics
from ikmo.eval.realism import feet_below_floor
from ikmo.postprocess import (
    LEGS,
    contact_segments,
    fix_foot_skating,
    floor_lift,
    keep_feet_above_floor,
    smooth_legs,
    two_bone_ik,
)
from tests.kin_fixtures import random_motion

#: (parent, child) of every leg bone: hip-knee, knee-ankle, ankle-toe.
LEG_BONES = [(a, b) for leg in LEGS.values() for a, b in pairwise(leg)]


def test_contact_segments() -> None:
    on = np.array([0, 1, 1, 0, 1, 0, 1, 1, 1], bool)
    assert contact_segments(on, min_frames=2) == [(1, 3), (6, 9)]


def test_two_bone_ik_reaches_and_keeps_lengths() -> None:
    hip, knee, ankle = np.array([0.1, 0.9, 0.0]), np.array([0.1, 0.5, 0.05]), np.array([0.1, 0.1, 0.0])
    target = np.array([0.2, 0.15, 0.15])
    k2, a2 = two_bone_ik(hip, knee, ankle, target)
    np.testing.assert_allclose(a2, target, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(k2 - hip), np.linalg.norm(knee - hip), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(a2 - k2), np.linalg.norm(ankle - knee), atol=1e-9)
    assert k2[2] > hip[2] - 0.05  # the knee keeps bending forward, as it did


def test_a_sliding_planted_foot_is_pinned() -> None:
    joints = random_motion(np.random.default_rng(0), 60, walk=0.0)
    joints[..., 1] -= joints[..., 1].min()  # on the floor
    slide = np.linspace(0, 0.3, 60)  # the left foot slides 30 cm while planted
    joints[:, [7, 10], 0] += slide[:, None]
    fixed = fix_foot_skating(joints)
    np.testing.assert_array_equal(fixed[:, 0], joints[:, 0])  # the pelvis path is untouched
    planted = joints[:, 10, 1] < 0.05
    drift = np.linalg.norm(np.diff(fixed[planted][:, 7, [0, 2]], axis=0), axis=-1)
    assert drift.max() < np.linalg.norm(np.diff(joints[planted][:, 7, [0, 2]], axis=0), axis=-1).max()
    for a, b in ((1, 4), (4, 7)):
        np.testing.assert_allclose(np.linalg.norm(fixed[:, a] - fixed[:, b], axis=-1), np.linalg.norm(joints[:, a] - joints[:, b], axis=-1), atol=1e-5)
    assert kinematics.skating_ratio(fixed) <= kinematics.skating_ratio(joints)


def test_a_foot_left_behind_by_the_pelvis_is_not_lifted() -> None:
    """A contact segment during which the pelvis walks 1.5 m away: pinning the foot fully
    would stretch the leg toward the anchor and lift the foot; it must stay on the ground."""
    joints = random_motion(np.random.default_rng(1), 60, walk=0.0)
    joints[..., 1] -= joints[..., 1].min()
    joints[:, :, 0] += np.linspace(0, 1.5, 60)[:, None]  # the whole body glides, feet planted
    contacts = np.ones((60, 4), np.float32)  # the model says: in contact all along
    fixed = fix_foot_skating(joints, contacts)
    np.testing.assert_array_equal(fixed[:, 0], joints[:, 0])
    lift = fixed[:, [7, 8, 10, 11], 1] - joints[:, [7, 8, 10, 11], 1]
    assert lift.max() < 1e-3, lift.max()
    for a, b in ((1, 4), (4, 7), (2, 5), (5, 8)):
        np.testing.assert_allclose(np.linalg.norm(fixed[:, a] - fixed[:, b], axis=-1), np.linalg.norm(joints[:, a] - joints[:, b], axis=-1), atol=1e-5)


@pytest.fixture(scope="module")
def jittery_walk(shared: Path) -> tuple[np.ndarray, np.ndarray]:
    """A real HumanML3D motion (rigid, 120 frames) and the same with 1 cm of frame-to-frame
    jitter on the legs, re-made rigid by the foot clean-up's own IK (as finishing hands it over)."""
    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    real = np.load(path)[:120].astype(np.float32)
    rng = np.random.default_rng(5)
    noisy = real.copy()
    for hip, knee, ankle, toe in LEGS.values():
        shake = rng.normal(scale=0.01, size=(len(real), 3)).astype(np.float32)
        target = real[:, ankle] + shake
        noisy[:, knee], noisy[:, ankle] = two_bone_ik(real[:, hip], real[:, knee], real[:, ankle], target)
        noisy[:, toe] = noisy[:, ankle] + (real[:, toe] - real[:, ankle])
    return real, noisy


def _leg_jerk(joints: np.ndarray) -> float:
    legs = [j for leg in LEGS.values() for j in leg[1:]]
    return float(np.linalg.norm(np.diff(joints[:, legs], n=3, axis=0), axis=-1).mean())


def test_smooth_legs_lowers_jerk_and_keeps_bones_pelvis_held_frames_and_ground(jittery_walk) -> None:
    real, noisy = jittery_walk
    held = np.zeros(len(noisy), bool)
    held[[30, 31, 80]] = True
    out = smooth_legs(noisy, 3.0, 1.0, held=held)
    assert _leg_jerk(out) < 0.5 * _leg_jerk(noisy), (_leg_jerk(out), _leg_jerk(noisy), _leg_jerk(real))
    # Only knees, ankles and toes move; the held frames not at all.
    moved = [j for leg in LEGS.values() for j in leg[1:]]
    still = [j for j in range(22) if j not in moved]
    np.testing.assert_array_equal(out[:, still], noisy[:, still])
    np.testing.assert_array_equal(out[held], noisy[held])
    for a, b in LEG_BONES:
        np.testing.assert_allclose(np.linalg.norm(out[:, a] - out[:, b], axis=-1), np.linalg.norm(noisy[:, a] - noisy[:, b], axis=-1), atol=1e-5)
    for _, _, _, toe in LEGS.values():
        low = noisy[:, toe, 1] < 0.05
        # Every toe frame stays on its side of the ground line, and a low toe near where it was
        # (the jitter is 1 cm a frame; a free toe moves by about that much).
        np.testing.assert_array_equal(out[:, toe, 1] < 0.05, low)
        shift = np.linalg.norm(out[low][:, toe, [0, 2]] - noisy[low][:, toe, [0, 2]], axis=-1)
        assert shift.mean() < 0.003 and shift.max() < 0.015, (shift.mean(), shift.max())


def test_the_clean_up_smooths_only_when_asked_and_rejects_bad_strengths(jittery_walk) -> None:
    _, noisy = jittery_walk
    plain = fix_foot_skating(noisy)
    smoothed = fix_foot_skating(noisy, smoothing=3.0, knee_smoothing=1.0)
    np.testing.assert_array_equal(fix_foot_skating(noisy, smoothing=0.0, knee_smoothing=5.0), plain)
    assert _leg_jerk(smoothed) < 0.6 * _leg_jerk(plain)
    assert kinematics.skating_ratio(smoothed) <= kinematics.skating_ratio(plain) + 0.02
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="foot smoothing"):
            fix_foot_skating(noisy, smoothing=bad)
        with pytest.raises(ValueError, match="knee smoothing"):
            fix_foot_skating(noisy, smoothing=1.0, knee_smoothing=bad)


FOOT_JOINTS = [j for leg in LEGS.values() for j in leg[2:]]  # ankles and toes


def _lowered_foot(joints: np.ndarray, side: str, frames: np.ndarray, drop: np.ndarray) -> np.ndarray:
    """``joints`` with one foot pushed ``drop`` metres down on ``frames`` by its own leg (two-bone
    IK from the hip, the foot's offset kept), as the sampler's toe-off sweeps it."""
    out = joints.copy()
    hip, knee, ankle, toe = LEGS[side]
    target = out[frames, ankle].copy()
    target[:, 1] -= drop
    foot = out[frames, toe] - out[frames, ankle]
    out[frames, knee], out[frames, ankle] = two_bone_ik(out[frames, hip], out[frames, knee], out[frames, ankle], target)
    out[frames, toe] = out[frames, ankle] + foot
    return out


def _assert_legs_only_lifted(out: np.ndarray, before: np.ndarray) -> None:
    """The pelvis and everything above the legs stay; bones keep their lengths; the feet move
    straight up (a planted foot does not slide)."""
    moved = [j for leg in LEGS.values() for j in leg[1:]]
    still = [j for j in range(22) if j not in moved]
    np.testing.assert_array_equal(out[:, still], before[:, still])
    for a, b in LEG_BONES:
        np.testing.assert_allclose(np.linalg.norm(out[:, a] - out[:, b], axis=-1), np.linalg.norm(before[:, a] - before[:, b], axis=-1), atol=1e-5)
    np.testing.assert_allclose(out[:, FOOT_JOINTS][..., [0, 2]], before[:, FOOT_JOINTS][..., [0, 2]], atol=1e-5)
    assert (out[:, FOOT_JOINTS, 1] >= before[:, FOOT_JOINTS, 1] - 1e-6).all()


def test_floor_lift_covers_every_depth_and_fades_smoothly() -> None:
    depth = np.zeros(60)
    depth[20:23] = [0.01, 0.04, 0.02]
    depth[40:50] = 0.015
    lift = floor_lift(depth, sigma=3.0)
    assert (lift >= depth - 1e-12).all()
    np.testing.assert_allclose(lift[40:50], 0.015)  # a run of sunk frames: one plateau
    assert lift[:5].max() < 1e-6 and lift[-3:].max() < 1e-3  # fades out, far frames untouched
    assert np.abs(np.diff(lift, n=2)).max() < 0.01  # no pop: curvature of a 3-frame Gaussian


def test_a_toe_swept_through_the_floor_is_lifted_out(jittery_walk) -> None:
    real, _ = jittery_walk
    _, _, _, toe = LEGS["left"]
    swing = np.flatnonzero(real[:, toe, 1] > 0.06)
    frames = swing[len(swing) // 2 - 2 : len(swing) // 2 + 3]  # five swing frames
    drop = real[frames, toe, 1] + np.array([0.01, 0.03, 0.045, 0.03, 0.01])  # down to 4.5 cm under the floor
    dipped = _lowered_foot(real, "left", frames, drop)
    assert dipped[:, FOOT_JOINTS, 1].min() < -0.04 and feet_below_floor(dipped, "humanml3d") > 0
    out = keep_feet_above_floor(dipped)
    assert out[:, FOOT_JOINTS, 1].min() >= -1e-6
    assert feet_below_floor(out, "humanml3d") == 0.0
    _assert_legs_only_lifted(out, dipped)
    far = np.abs(np.arange(len(real))[:, None] - frames[None]).min(axis=1) > 12  # beyond 4σ
    np.testing.assert_allclose(out[far], dipped[far], atol=1e-5)  # the lift's Gaussian tail: micrometres
    np.testing.assert_array_equal(out[:, list(LEGS["right"])], dipped[:, list(LEGS["right"])])  # the other leg was above


def test_a_sunk_body_bends_its_knees_and_fixed_frames_stay(jittery_walk) -> None:
    """A pelvis pinned 2 cm lower than the body stands puts both planted feet in the floor:
    every frame but the fixed ones comes out, the fixed ones exactly as they were."""
    real, _ = jittery_walk
    sunk = real - np.array([0.0, 0.02, 0.0], np.float32)
    fixed = np.zeros(len(real), bool)
    fixed[[30, 80]] = True
    out = keep_feet_above_floor(sunk, fixed=fixed)
    np.testing.assert_array_equal(out[fixed], sunk[fixed])
    assert out[~fixed][:, FOOT_JOINTS, 1].min() >= -1e-6
    _assert_legs_only_lifted(out, sunk)
    for hip, _, ankle, toe in LEGS.values():  # a lifted foot's hip-to-ankle distance is shorter: the knee bent
        lifted = ~fixed & (sunk[:, [ankle, toe], 1].min(axis=1) < 0)
        before = np.linalg.norm(sunk[lifted, ankle] - sunk[lifted, hip], axis=-1)
        after = np.linalg.norm(out[lifted, ankle] - out[lifted, hip], axis=-1)
        assert (after < before).all()


def test_the_clean_up_ends_above_the_floor_unless_told_not_to(jittery_walk) -> None:
    _, noisy = jittery_walk
    sunk = noisy - np.array([0.0, 0.03, 0.0], np.float32)
    assert fix_foot_skating(sunk, smoothing=3.0, knee_smoothing=1.0)[:, FOOT_JOINTS, 1].min() >= -1e-6
    left = fix_foot_skating(sunk, floor=None)
    assert left[:, FOOT_JOINTS, 1].min() < -0.01
    np.testing.assert_allclose(fix_foot_skating(sunk, floor=-1.0), left)  # a floor nothing is under: no change
