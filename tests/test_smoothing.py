"""The jitter removal of finishing (ikmo.smoothing): the smoother against a dense solve of its
normal equations, what it keeps, and what the user receives with it on and off."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikmo import kinematics
from ikmo.eval.realism import jerk
from ikmo.finish import FinishOptions, finish_motion, grounded_feet, held_entries
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.skeleton import HUMANML3D
from ikmo.smoothing import HELD_WEIGHT, SMOOTHING, smooth_held, smooth_keeping_side, whittaker


def _dense_reference(y: np.ndarray, held: np.ndarray, strength: float, weights: np.ndarray | None = None) -> np.ndarray:
    """``argmin Σ w (x − y)² + λ ‖D³x‖²`` by the dense normal equations, D³ from numpy's diff;
    ``w`` is :data:`HELD_WEIGHT` on ``held`` entries and 1 elsewhere, or ``weights``."""
    d3 = np.diff(np.eye(len(y)), n=3, axis=0)
    w = np.diag(np.where(held, HELD_WEIGHT, 1.0) if weights is None else weights)
    return np.linalg.solve(w + strength * d3.T @ d3, w @ y)


def test_weighted_smoothing_matches_the_dense_normal_equations() -> None:
    rng = np.random.default_rng(6)
    y = rng.normal(size=(30, 3))
    weights = rng.uniform(0.5, 300.0, size=(30, 3))
    out = whittaker(y, weights, 2.0)
    shared = whittaker(y, weights[:, 0], 2.0)  # one weight column for all: one solve
    for c in range(3):
        np.testing.assert_allclose(out[:, c], _dense_reference(y[:, c], None, 2.0, weights[:, c]), atol=1e-9)
        np.testing.assert_allclose(shared[:, c], _dense_reference(y[:, c], None, 2.0, weights[:, 0]), atol=1e-9)


def test_keeping_sides_holds_the_frames_the_smoother_would_carry_across() -> None:
    """A foot's height with a sharp dip to the ground: plain smoothing spreads the dip over
    frames that were in the air and carries some of them under the line; keeping sides does not."""
    height = np.full(40, 0.20)
    height[18:22] = 0.02
    weights = np.ones(40)
    plain = whittaker(height[:, None], weights, 5.0)[:, 0]
    assert ((plain < 0.05) != (height < 0.05)).any()
    kept = smooth_keeping_side(height, weights, 5.0, 0.05)
    np.testing.assert_array_equal(kept < 0.05, height < 0.05)
    assert np.abs(np.diff(kept, 3)).sum() < np.abs(np.diff(height, 3)).sum()


def test_the_smoother_matches_the_dense_normal_equations() -> None:
    rng = np.random.default_rng(0)
    y = rng.normal(size=(40, 3, 2))
    held = rng.random((40, 3)) < 0.2
    for strength in (0.1, 1.0, 30.0):
        out = smooth_held(y, held, strength)
        for n in range(3):
            for c in range(2):
                np.testing.assert_allclose(out[:, n, c], _dense_reference(y[:, n, c], held[:, n], strength), atol=1e-9)


def test_held_entries_stay_and_constant_acceleration_passes() -> None:
    t = np.arange(50, dtype=np.float64)
    ballistic = (0.5 * 0.01 * t**2 - 0.3 * t + 2.0)[:, None, None] * np.ones((1, 2, 3))
    np.testing.assert_allclose(smooth_held(ballistic, None, 100.0), ballistic, atol=1e-9)
    noisy = ballistic + np.random.default_rng(1).normal(scale=0.05, size=ballistic.shape)
    held = np.zeros((50, 2), bool)
    held[[0, 17, 49], 0] = True
    out = smooth_held(noisy, held, 10.0)
    assert np.abs(out[held] - noisy[held]).max() < 1e-6
    # The free entries come nearer the clean curve, and the jerk drops several-fold.
    free = ~held
    assert np.abs(out[free] - ballistic[free]).mean() < 0.5 * np.abs(noisy[free] - ballistic[free]).mean()
    assert np.abs(np.diff(out, 3, axis=0)).mean() < 0.2 * np.abs(np.diff(noisy, 3, axis=0)).mean()


def test_off_short_and_bad_inputs() -> None:
    y = np.random.default_rng(2).normal(size=(10, 4, 3)).astype(np.float32)
    np.testing.assert_array_equal(smooth_held(y, None, 0.0), y)
    np.testing.assert_array_equal(smooth_held(y[:3], None, 5.0), y[:3])  # no third difference
    assert smooth_held(y, None, 1.0).dtype == np.float32
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="smoothing strength"):
            smooth_held(y, None, bad)
        with pytest.raises(ValueError, match="finish smoothing"):
            FinishOptions(smoothing=bad)
        with pytest.raises(ValueError, match="smoothing: expected a finite strength"):
            GenerationOptions(smoothing=bad)
    with pytest.raises(ValueError, match=r"held: expected \[10, 4\]"):
        smooth_held(y, np.zeros((10, 3), bool), 1.0)


def test_held_entries_name_what_the_controls_fix() -> None:
    traj_mask = np.zeros(6, bool)
    traj_mask[[1, 4]] = True
    pose_mask = np.zeros(6, bool)
    pose_mask[2] = True
    joint_mask = np.zeros((6, 22), bool)
    joint_mask[2, [3, 9]] = True
    path = np.zeros((6, 22), bool)
    path[5, 21] = True
    held = held_entries((6, 22), traj_mask, pose_mask, joint_mask, path, None)
    assert set(zip(*np.nonzero(held), strict=True)) == {(1, 0), (4, 0), (2, 3), (2, 9), (5, 21)}
    assert held_entries((6, 22), None, pose_mask, None)[2].all()  # no joint mask: the whole pose


def test_grounded_feet_hold_labelled_and_low_feet() -> None:
    joints = np.zeros((4, 22, 3), np.float32)
    joints[:, [10, 11], 1] = [[0.3, 0.3], [0.05, 0.3], [0.3, 0.3], [0.3, 0.3]]  # toes: the left one low on frame 1
    contacts = np.zeros((4, 4), np.float32)
    contacts[2, 3] = 1.0  # the right toe labelled on the ground on frame 2
    held = grounded_feet(joints, contacts)
    assert set(zip(*np.nonzero(held), strict=True)) == {(1, 7), (1, 10), (2, 8), (2, 11)}


@pytest.fixture(scope="module")
def real_motion(shared: Path) -> np.ndarray:
    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    return np.load(path)[:120].astype(np.float32)


def test_finishing_removes_jitter_and_keeps_the_controls(real_motion: np.ndarray) -> None:
    """A real motion with 1 cm of frame-to-frame jitter on every joint: finished with the
    default smoothing its jerk is far lower than finished without, and the trajectory points and
    the keyframe are met as well as without."""
    rng = np.random.default_rng(3)
    jittery = real_motion + rng.normal(scale=0.01, size=real_motion.shape).astype(np.float32)
    jittery[..., 1] = np.maximum(jittery[..., 1], real_motion[..., 1].min())
    features = kinematics.features_from_joints(jittery)
    sampled = kinematics.recover_joints(features)
    frames = len(features)
    traj, traj_mask = np.zeros((frames, 3), np.float32), np.zeros(frames, bool)
    traj_mask[::20] = True
    traj[traj_mask] = sampled[traj_mask, 0]
    poses, pose_mask = np.zeros((frames, 22, 3), np.float32), np.zeros(frames, bool)
    poses[50], pose_mask[50] = sampled[50], True
    controls = {"traj": traj, "traj_mask": traj_mask, "poses": poses, "pose_mask": pose_mask}
    _, rough = finish_motion(features, HUMANML3D, **controls, options=FinishOptions(smoothing=0.0))
    _, smooth = finish_motion(features, HUMANML3D, **controls, options=FinishOptions())
    assert jerk(smooth[None], HUMANML3D) < 0.6 * jerk(rough[None], HUMANML3D)
    for out in (rough, smooth):
        assert np.linalg.norm(out[traj_mask, 0] - traj[traj_mask], axis=-1).max() < 0.01
        assert np.linalg.norm(out[50] - poses[50], axis=-1).mean() < 0.01


def test_what_the_user_receives_with_smoothing_on_and_off() -> None:
    """Same seed, same sampler output: the finished motion with the default smoothing is
    smoother than with it off, meets the same controls, and says which it was."""
    from ikmo.generate import build_spec

    pipe = IKMoPipeline.from_pretrained()
    spec = build_spec("a person walks forward", trajectory="line:length=3", keyframes=[], length=100)
    (on,) = pipe.generate_spec(spec, options=GenerationOptions(progress=False, seed=4))
    (off,) = pipe.generate_spec(spec, options=GenerationOptions(progress=False, seed=4, smoothing=0.0))
    assert on.meta["smoothing"] == SMOOTHING > 0 and off.meta["smoothing"] == 0.0
    assert jerk(on.joints[None], HUMANML3D) < jerk(off.joints[None], HUMANML3D)
    for m in (on, off):
        assert np.linalg.norm(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask], axis=-1).max() < 0.02
        np.testing.assert_allclose(kinematics.recover_joints(m.features), m.joints, atol=1e-3)
