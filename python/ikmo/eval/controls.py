"""Control signals for evaluation, drawn from real test motions, and the control metrics.

**Signals.** At a sparsity level (1, 2, 5 frames, 25 % or 100 % of a motion's frames) the
pelvis trajectory and the keyframe poses each get that many frames, drawn independently and
uniformly from the motion's frames by a seeded generator (the paper's random timestamps).
At ``everyN`` both get every N-th frame from the first (the in-betweening setting).
Targets are the real motion's recovered joints. For the rotation study each keyframe pose is
rotated about its pelvis by a random axis and an angle uniform in ±``rotate_degrees``.

**Which joint-frames count as controlled** (our choice for IKMo's pelvis + keyframe setting;
OmniControl's metric formulas over them):

* the pelvis at every trajectory frame, with the trajectory point as the target;
* every joint at every keyframe, with the target placed by the paper's ``Align``: the real
  pose moved onto the trajectory point when the frame has one, else onto the generated
  pelvis's x/z (heights and the pose's shape are kept). A keyframe pose carries no trusted
  global x/z in IKMo (it may come from an image), so its placement is not counted as error.

Targets are always the *unperturbed* real motion: a rotated evaluation pose is noise on the
input, not a new target. Pose Dist (pelvis-centred, at keyframes) and pelvis-only errors are
reported beside them. Distances are in metres for every skeleton (``ikmo.kinematics`` converts KIT).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ikmo import kinematics
from ikmo.control import Controls, frames_for_level, level_stride, random_rotation_matrices, rotate_poses
from ikmo.errors import ShapeError
from ikmo.skeleton import Skeleton

#: Names of the rows ``ikmo.kinematics.control_errors`` returns, in order.
ROW_NAMES = ("traj_fail_20cm", "traj_fail_50cm", "kps_fail_20cm", "kps_fail_50cm", "mean_err")


@dataclass
class EvalControls:
    """What the model is given (``given``, poses possibly rotated) and the real targets (``truth``)."""

    given: Controls
    truth: Controls
    level: str

    def select(self, idx: list[int], frames: int) -> tuple[Controls, Controls]:
        """The rows ``idx``, cut to ``frames`` frames (for one generation batch)."""

        def take(c: Controls) -> Controls:
            return Controls(c.traj[idx, :frames], c.traj_mask[idx, :frames], c.poses[idx, :frames], c.pose_mask[idx, :frames])

        return take(self.given), take(self.truth)


def _frames(length: int, count: int, total: int, generator: torch.Generator) -> torch.Tensor:
    mask = torch.zeros(total, dtype=torch.bool)
    mask[torch.randperm(length, generator=generator)[:count]] = True
    return mask


def sample_eval_controls(
    joints: np.ndarray | torch.Tensor,
    lengths: list[int] | np.ndarray,
    level: str,
    generator: torch.Generator,
    rotate_degrees: float = 0.0,
) -> EvalControls:
    """Controls for real joints ``[B, T, J, 3]`` (world space, padded) at ``level``."""
    j = torch.as_tensor(np.asarray(joints), dtype=torch.float32)
    if j.ndim != 4 or j.shape[-1] != 3:
        raise ShapeError(f"joints: expected [B, T, J, 3], got {tuple(j.shape)}")
    b, t = j.shape[:2]
    lengths = [int(n) for n in lengths]
    if len(lengths) != b or any(not 1 <= n <= t for n in lengths):
        raise ShapeError(f"lengths: expected {b} values in 1..{t}, got {lengths}")
    traj_mask = torch.zeros(b, t, dtype=torch.bool)
    pose_mask = torch.zeros(b, t, dtype=torch.bool)
    stride = level_stride(level)
    for i, n in enumerate(lengths):
        if stride is not None:  # both controls on the same regular frames (in-betweening)
            traj_mask[i, 0:n:stride] = True
            pose_mask[i, 0:n:stride] = True
            continue
        count = frames_for_level(level, n)
        traj_mask[i] = _frames(n, count, t, generator)
        pose_mask[i] = _frames(n, count, t, generator)
    traj = j[:, :, 0] * traj_mask[..., None]
    poses = j * pose_mask[..., None, None]
    truth = Controls(traj, traj_mask, poses, pose_mask)
    given_poses = poses
    if rotate_degrees > 0:
        flat = j.reshape(b * t, *j.shape[2:])
        rot = random_rotation_matrices(b * t, rotate_degrees, generator)
        given_poses = rotate_poses(flat, rot).reshape(j.shape) * pose_mask[..., None, None]
    given = Controls(traj.clone(), traj_mask.clone(), given_poses, pose_mask.clone())
    return EvalControls(given, truth, str(level))


def control_targets(joints: np.ndarray, truth: Controls) -> tuple[np.ndarray, np.ndarray]:
    """Per joint-frame targets ``[B, T, J, 3]`` and the controlled mask ``[B, T, J]`` for
    generated ``joints`` (see the module docstring)."""
    tm = truth.traj_mask.numpy()
    pm = truth.pose_mask.numpy()
    traj = truth.traj.numpy()
    aligned = kinematics.align_pose(joints, truth.poses.numpy(), pm, traj, tm)
    hint = np.where(pm[..., None, None], aligned, 0.0).astype(np.float32)
    mask = np.repeat(pm[..., None], joints.shape[2], axis=-1)
    hint[:, :, 0] = np.where(tm[..., None], traj, hint[:, :, 0])
    mask[:, :, 0] |= tm
    return hint, mask


def aggregate_rows(rows: np.ndarray) -> dict[str, float]:
    """OmniControl's aggregation of per-sequence rows: Traj.err = mean of ``traj_fail``,
    Loc.err = mean of ``kps_fail``, Avg.err = mean of ``mean_err`` (sequences without a
    controlled entry are left out)."""
    r = np.asarray(rows, dtype=np.float64).reshape(-1, len(ROW_NAMES))
    keep = np.all(np.isfinite(r), axis=1)
    if not keep.any():
        return {k: float("nan") for k in ("traj_err_20", "traj_err_50", "loc_err_20", "loc_err_50", "avg_err")}
    m = r[keep].mean(axis=0)
    return {"traj_err_20": float(m[0]), "traj_err_50": float(m[1]), "loc_err_20": float(m[2]),
            "loc_err_50": float(m[3]), "avg_err": float(m[4])}


def control_metrics(joints: np.ndarray, hint: np.ndarray, mask: np.ndarray, skeleton: Skeleton | str | None = None) -> dict[str, float]:
    """Traj.err / Loc.err (20 and 50 cm) and Avg.err (m) of ``joints`` against ``hint`` where
    ``mask`` marks the controlled joint-frames."""
    return aggregate_rows(kinematics.control_errors(joints, hint, mask, skeleton=skeleton))
