"""Control signals from real motions and the control metrics (parity with the original code)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.control import frames_for_level
from ikmo.eval import records
from ikmo.eval.controls import aggregate_rows, control_metrics, control_targets, sample_eval_controls
from ikmo.skeleton import HUMANML3D
from tests.test_eval_fixtures import class_motion


def test_control_metrics_equal_the_original_code_on_the_parity_vectors(parity) -> None:
    """OmniControl aggregates its per-sequence rows by their mean: Traj.err = traj_fail,
    Loc.err = kps_fail, Avg.err = mean_err (50 cm and 20 cm)."""
    got = control_metrics(parity["skate_joints"], parity["control_hint"], parity["control_mask"])
    rows = parity["control_rows"]
    expected = {"traj_err_20": rows[:, 0].mean(), "traj_err_50": rows[:, 1].mean(), "loc_err_20": rows[:, 2].mean(),
                "loc_err_50": rows[:, 3].mean(), "avg_err": rows[:, 4].mean()}
    for k, v in expected.items():
        assert got[k] == pytest.approx(v, abs=1e-6), k
    skating = kinematics.skating_ratio(parity["skate_joints"], np.array([196] * len(rows)))
    assert float(np.mean(skating)) == pytest.approx(parity["skate_ratio"].mean(), abs=1e-9)


def test_aggregation_leaves_out_uncontrolled_sequences() -> None:
    rows = np.array([[1, 1, 0.5, 0.25, 0.3], [np.nan] * 5, [0, 0, 0.0, 0.0, 0.1]])
    got = aggregate_rows(rows)
    assert got["traj_err_50"] == 0.5 and got["loc_err_50"] == 0.125 and got["avg_err"] == pytest.approx(0.2)


def evaluate_controls(joints: np.ndarray, lengths: list[int], truth, skeleton) -> dict[str, float]:
    """The per-motion metrics of ``joints`` (also the reference), averaged over the motions."""
    per = records.measure(joints, joints, lengths, truth, skeleton)
    with np.errstate(invalid="ignore"):
        return {k: float(np.nanmean(v)) for k, v in per.items()}


def _real(n: int = 3, frames: int = 60) -> tuple[np.ndarray, list[int]]:
    rng = np.random.default_rng(0)
    lengths = [frames, frames - 12, frames - 20][:n]
    joints = np.zeros((n, frames, 22, 3), dtype=np.float32)
    for i, length in enumerate(lengths):
        joints[i, :length] = class_motion("a person walks forward", length, rng)
    return joints, lengths


@pytest.mark.parametrize("level", ["1", "2", "5", "25%", "100%", "every10"])
def test_eval_controls_follow_the_sparsity_level(level: str) -> None:
    joints, lengths = _real()
    ec = sample_eval_controls(joints, lengths, level, torch.Generator().manual_seed(3))
    for i, n in enumerate(lengths):
        for mask in (ec.given.traj_mask[i], ec.given.pose_mask[i]):
            assert int(mask.sum()) == frames_for_level(level, n)
            assert not mask[n:].any()
        tm = ec.truth.traj_mask[i]
        np.testing.assert_array_equal(ec.truth.traj[i][tm].numpy(), joints[i][tm.numpy(), 0])
        pm = ec.truth.pose_mask[i]
        np.testing.assert_array_equal(ec.truth.poses[i][pm].numpy(), joints[i][pm.numpy()])
    if level == "every10":  # both controls on frames 0, 10, 20, ...
        for i, n in enumerate(lengths):
            assert ec.given.traj_mask[i].nonzero().flatten().tolist() == list(range(0, n, 10))
            assert torch.equal(ec.given.pose_mask[i], ec.given.traj_mask[i])
    again = sample_eval_controls(joints, lengths, level, torch.Generator().manual_seed(3))
    assert torch.equal(again.given.traj_mask, ec.given.traj_mask) and torch.equal(again.given.pose_mask, ec.given.pose_mask)


def test_rotated_eval_poses_keep_the_frames_and_the_bones() -> None:
    joints, lengths = _real()
    plain = sample_eval_controls(joints, lengths, "5", torch.Generator().manual_seed(4))
    rot = sample_eval_controls(joints, lengths, "5", torch.Generator().manual_seed(4), rotate_degrees=15)
    assert torch.equal(plain.given.pose_mask, rot.given.pose_mask) and torch.equal(plain.given.traj_mask, rot.given.traj_mask)
    assert torch.equal(rot.truth.poses, plain.truth.poses)  # the targets stay the real poses
    pm = rot.given.pose_mask
    a, b = plain.given.poses[pm], rot.given.poses[pm]  # [K, 22, 3]
    torch.testing.assert_close(a[:, 0], b[:, 0])  # rotated about the pelvis
    ra, rb = a - a[:, :1], b - b[:, :1]
    torch.testing.assert_close(ra.norm(dim=-1), rb.norm(dim=-1), atol=1e-5, rtol=0)
    cos = (ra * rb).sum(-1) / (ra.norm(dim=-1) * rb.norm(dim=-1)).clamp(min=1e-9)
    angles = torch.rad2deg(torch.arccos(cos.clamp(-1, 1)))[:, 1:]
    assert angles.max() <= 15.01 and angles.max() > 1.0


def test_real_motions_score_zero_and_offsets_show_where_they_are_counted() -> None:
    joints, lengths = _real()
    ec = sample_eval_controls(joints, lengths, "5", torch.Generator().manual_seed(5))
    exact = evaluate_controls(joints, lengths, ec.truth, HUMANML3D)
    for k in ("traj_err_50", "loc_err_20", "avg_err", "pose_dist", "pelvis_avg_err"):
        assert exact[k] == pytest.approx(0.0, abs=1e-6), k
    # Shift the whole motion 0.3 m along x: trajectory frames are off by 0.3 m (pelvis and,
    # via Align onto the trajectory point, every joint of a keyframe there); keyframes without
    # a trajectory point follow the generated pelvis, so their placement is not an error.
    moved = joints + np.array([0.3, 0, 0], dtype=np.float32)
    got = evaluate_controls(moved, lengths, ec.truth, HUMANML3D)
    hint, mask = control_targets(moved, ec.truth)
    err = np.linalg.norm(moved - hint, axis=-1)[mask]
    at_traj = np.broadcast_to(ec.truth.traj_mask.numpy()[..., None], mask.shape)[mask]
    np.testing.assert_allclose(err[at_traj], 0.3, atol=1e-5)
    np.testing.assert_allclose(err[~at_traj], 0.0, atol=1e-5)
    assert got["pelvis_avg_err"] == pytest.approx(0.3, abs=1e-5)
    assert got["loc_err_50"] == 0.0 and got["traj_err_50"] == 0.0 and got["traj_err_20"] == 1.0
    assert got["pose_dist"] == pytest.approx(0.0, abs=1e-6)
    # Bending the keyframe poses shows up in Pose Dist.
    bent = moved.copy()
    bent[:, :, 20] += np.array([0, 0.1, 0], dtype=np.float32)
    assert evaluate_controls(bent, lengths, ec.truth, HUMANML3D)["pose_dist"] == pytest.approx(0.1 / 22, abs=1e-5)
