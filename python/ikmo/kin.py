"""Deprecated alias of :mod:`ikmo.kinematics` (kept for one release): import from there.

``ikmo.kin`` was the Rust front and ``ikmo.kinematics`` the torch twin; both now live in the
package :mod:`ikmo.kinematics`, which picks the backend once.
"""

from __future__ import annotations

import warnings

from ikmo.kinematics import (
    GuidanceResult,
    adaptive_alpha,
    align_pose,
    backend,
    control_errors,
    features_from_joints,
    guidance_loss_grad,
    joint_loss_grad,
    pose_dist,
    recover_joints,
    skating_ratio,
)

warnings.warn("ikmo.kin is deprecated: use ikmo.kinematics (the same functions)", DeprecationWarning, stacklevel=2)

__all__ = [
    "GuidanceResult",
    "adaptive_alpha",
    "align_pose",
    "backend",
    "control_errors",
    "features_from_joints",
    "guidance_loss_grad",
    "joint_loss_grad",
    "pose_dist",
    "recover_joints",
    "skating_ratio",
]
