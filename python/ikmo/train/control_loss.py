"""The control task's position loss: the predicted clean motion's joints at the controlled frames.

The feature MSE gives the pelvis path almost no weight (its 3 root-velocity features of 263,
and an error there only shows after integration over the frames before), so a ControlNet trained
on it alone barely learns to follow a trajectory (docs/training.md). This term measures what the
controls ask for, in metres: the pelvis recovered from the predicted x0 at the trajectory frames
against the real pelvis, and the root-relative joints at the keyframe frames against the real
pose. Both go through the differentiable torch twin of ``recover_from_ric``.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ikmo.control import Controls
from ikmo.kinematics import torch_twin
from ikmo.skeleton import Skeleton


class PositionLoss(NamedTuple):
    traj: torch.Tensor  # mean squared pelvis error at trajectory frames (m²)
    pose: torch.Tensor  # mean squared root-relative joint error at keyframe frames (m²)


def _masked_mean(squared: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    weight = mask.to(squared.dtype)
    return (squared * weight).sum() / weight.sum().clamp(min=1.0)


def control_position_loss(
    pred_features: torch.Tensor, real_joints: torch.Tensor, controls: Controls, frame_mask: torch.Tensor, skeleton: Skeleton
) -> PositionLoss:
    """``pred_features [B,T,D]`` (de-normalised), ``real_joints [B,T,J,3]`` (the training
    motion's joints, skeleton units), ``frame_mask [B,T]`` (True = real frame)."""
    joints = torch_twin.recover_from_ric(pred_features.float(), skeleton) / skeleton.units_per_metre
    real = real_joints.to(joints) / skeleton.units_per_metre
    pelvis_sq = (joints[:, :, 0] - real[:, :, 0]).pow(2).sum(-1)
    local_sq = ((joints - joints[:, :, :1]) - (real - real[:, :, :1])).pow(2).sum(-1)  # [B, T, J]
    traj = _masked_mean(pelvis_sq, controls.traj_mask & frame_mask)
    targets = controls.pose_targets & frame_mask[..., None]
    pose = _masked_mean(local_sq, targets)
    return PositionLoss(traj, pose)
