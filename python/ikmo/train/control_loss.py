"""The control task's position loss: the predicted clean motion's joints at the controlled frames.

The feature MSE gives the pelvis path almost no weight (its 3 root-velocity features of 263,
and an error there only shows after integration over the frames before), so a ControlNet trained
on it alone barely learns to follow a trajectory (docs/training.md). This term measures what the
controls ask for, in metres: the pelvis recovered from the predicted x0 at the trajectory frames
against the real pelvis, and the root-relative joints at the keyframe frames against the real
pose. Both go through the differentiable torch twin of ``recover_from_ric``.

A third term is about the frames beside a keyframe: a ControlNet that learns to put a keyframe's
joints in place but not the frames around it snaps the pose in, a kink the evaluation's keyframe
jerk sees (docs/training.md, "Sharp keyframes"). It penalises the second difference in time of
the prediction's error (predicted minus real joints: root-relative by default, ``kink_frame="world"``
with the pelvis in it) at the frames within ``KEYFRAME_WINDOW`` of a keyframe: an error that is
the same on the keyframe and its neighbours costs nothing, one that jumps at the keyframe does.
In the world the pelvis error's kinks (the predicted root velocity's changes from frame to frame)
are in the term too; root-relative it is about the pose alone.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ikmo.control import Controls
from ikmo.eval.realism import KEYFRAME_WINDOW
from ikmo.kinematics import torch_twin
from ikmo.skeleton import Skeleton


class PositionLoss(NamedTuple):
    traj: torch.Tensor  # mean squared pelvis error at trajectory frames (m²)
    pose: torch.Tensor  # mean squared root-relative joint error at keyframe frames (m²)
    keyframe_kink: torch.Tensor  # mean squared second difference of the joint error beside keyframes (m²)


def _masked_mean(squared: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    weight = mask.to(squared.dtype)
    return (squared * weight).sum() / weight.sum().clamp(min=1.0)


def control_position_loss(
    pred_features: torch.Tensor,
    real_joints: torch.Tensor,
    controls: Controls,
    frame_mask: torch.Tensor,
    skeleton: Skeleton,
    kink_frame: str = "pelvis",
) -> PositionLoss:
    """``pred_features [B,T,D]`` (de-normalised), ``real_joints [B,T,J,3]`` (the training
    motion's joints, skeleton units), ``frame_mask [B,T]`` (True = real frame); ``kink_frame``
    one of ``ikmo.train.config.KINK_FRAMES``, where the keyframe-kink term measures the error."""
    joints = torch_twin.recover_from_ric(pred_features.float(), skeleton) / skeleton.units_per_metre
    real = real_joints.to(joints) / skeleton.units_per_metre
    pelvis_sq = (joints[:, :, 0] - real[:, :, 0]).pow(2).sum(-1)
    local_error = (joints - joints[:, :, :1]) - (real - real[:, :, :1])
    local_sq = local_error.pow(2).sum(-1)  # [B, T, J]
    traj = _masked_mean(pelvis_sq, controls.traj_mask & frame_mask)
    targets = controls.pose_targets & frame_mask[..., None]
    pose = _masked_mean(local_sq, targets)
    kink_error = local_error if kink_frame == "pelvis" else joints - real
    return PositionLoss(traj, pose, _keyframe_kink(kink_error, targets.any(-1), frame_mask))


def _keyframe_kink(error: torch.Tensor, keyframes: torch.Tensor, frame_mask: torch.Tensor) -> torch.Tensor:
    """``error [B,T,J,3]`` (m), ``keyframes``/``frame_mask [B,T]``: the mean squared norm of
    ``e(t+1) − 2e(t) + e(t−1)`` over every joint and every frame t within ``KEYFRAME_WINDOW`` of a
    keyframe whose three frames are real."""
    if error.shape[1] < 3:
        return error.new_zeros(())
    kink_sq = (error[:, 2:] - 2 * error[:, 1:-1] + error[:, :-2]).pow(2).sum(-1)  # [B, T-2, J], centred on 1..T-2
    near = torch.nn.functional.max_pool1d(keyframes.float()[:, None], 2 * KEYFRAME_WINDOW + 1, stride=1, padding=KEYFRAME_WINDOW)[:, 0] > 0
    inside = frame_mask[:, 2:] & frame_mask[:, 1:-1] & frame_mask[:, :-2]
    centres = (near[:, 1:-1] & inside)[..., None].expand_as(kink_sq)
    return _masked_mean(kink_sq, centres)
