"""Speed augmentation: a clip played faster or slower, as features the model trains on.

The trajectory encoder should learn paths, not the speeds of the clips it saw. A clip's
features are re-timed through its joints: recovered (the root integrated to world positions,
so the pelvis path is exact), sampled at ``factor`` times the original rate by linear
interpolation between frames, and turned back into features by HumanML3D's processing
(velocities, rotations and contacts recomputed at the new speed; the bones that interpolation
shortens where a limb turns fast get their lengths back, 0.3 mm from the interpolated joints
on average, up to 5 cm on a fast hand). ``factor`` 1.25 plays the clip 25 % faster (a fifth
fewer frames); within the human range the training config allows (``speed_augment``), the
caption still describes the motion.
"""

from __future__ import annotations

import math

import numpy as np

from ikmo import kinematics
from ikmo.errors import ShapeError
from ikmo.skeleton import Skeleton


def retimed_length(frames: int, factor: float) -> int:
    """Frames of a ``frames``-frame clip played ``factor`` times as fast (at least 2)."""
    return max(2, round((frames - 1) / factor) + 1)


def retime_joints(joints: np.ndarray, factor: float) -> np.ndarray:
    """``joints [T, J, 3]`` sampled at ``factor`` times the original rate (linear between frames)."""
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"speed factor: expected a finite factor > 0, got {factor}")
    joints = np.asarray(joints, np.float64)
    if joints.ndim != 3 or joints.shape[0] < 2:
        raise ShapeError(f"joints: expected [T >= 2, J, 3], got {list(joints.shape)}")
    frames = joints.shape[0]
    times = np.minimum(np.arange(retimed_length(frames, factor)) * factor, frames - 1)
    lo = np.minimum(np.floor(times).astype(int), frames - 2)
    w = (times - lo)[:, None, None]
    return (1 - w) * joints[lo] + w * joints[lo + 1]


def retime_features(features: np.ndarray, factor: float, skeleton: Skeleton) -> np.ndarray:
    """De-normalised ``features [T, D]`` of the clip played ``factor`` times as fast; HumanML3D
    only (KIT's processing needs the clip's own skeleton). ``factor`` 1 gives the clip back
    up to the processing's round trip (millimetres)."""
    if skeleton.name != "humanml3d":
        raise ValueError(f"speed augmentation: needs HumanML3D's target skeleton, not {skeleton.name!r}")
    joints = kinematics.recover_joints(np.asarray(features, np.float32), skeleton=skeleton)
    # One joint frame more than the features: the processing's velocities drop the last.
    moved = retime_joints(joints, factor)
    moved = np.concatenate([moved, 2 * moved[-1:] - moved[-2:-1]])
    return kinematics.features_from_joints(moved.astype(np.float32), skeleton=skeleton)


__all__ = ["retime_features", "retime_joints", "retimed_length"]
