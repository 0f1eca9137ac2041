"""Types of ``ikmo._kin``, the Rust kinematics core (``crates/ikmo-kin``, pyo3).

Arrays come batched (``[B, T, ...]``), C- or otherwise laid out, of exactly the dtype named:
float32 for motion data, bool for masks (``ikmo.kin`` converts other inputs first). Bad
input raises a subclass of :class:`KinError`, one class per kind of fault.
"""

from typing import Any, TypeAlias

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KinDegenerateError",
    "KinError",
    "KinMismatchError",
    "KinNonFiniteError",
    "KinShapeError",
    "KinTooShortError",
    "KinUnknownSkeletonError",
    "__version__",
    "align_pose",
    "control_errors",
    "features_from_joints",
    "guidance_descend",
    "guidance_loss_grad",
    "joint_descend",
    "joint_loss_grad",
    "num_threads",
    "plant_descend",
    "pose_dist",
    "recover_joints",
    "skating_ratio",
    "skeleton_table",
]

__version__: str

_F32Array: TypeAlias = NDArray[np.float32]
"""Motion data, statistics and steps: float32 only."""
_F64Array: TypeAlias = NDArray[np.float64]
_BoolArray: TypeAlias = NDArray[np.bool_]
"""Frame and joint masks."""

class KinError(ValueError):
    """Bad input to an ikmo-kin kernel; base of the classes below."""

class KinShapeError(KinError):
    """An array has the wrong rank or size."""

class KinMismatchError(KinError):
    """Two arguments disagree on a shared dimension."""

class KinNonFiniteError(KinError):
    """A value the computation uses is NaN or infinite."""

class KinTooShortError(KinError):
    """A sequence has too few frames for the operation."""

class KinUnknownSkeletonError(KinError):
    """A skeleton name ikmo does not know."""

class KinDegenerateError(KinError):
    """The input is geometrically degenerate (for example coincident joints)."""

def skeleton_table(name: str) -> dict[str, Any]:
    """The skeleton's facts (joint names, parents, offsets, chains, feet, units, fps, ...)."""

def recover_joints(features: _F32Array, skeleton_name: str) -> _F32Array:
    """Features ``[B, T, D]`` → global joints ``[B, T, J, 3]``."""

def features_from_joints(
    joints: _F32Array, skeleton_name: str, target_offsets: _F64Array | None = None,
    contact_threshold: float | None = None,
) -> tuple[_F64Array, _F64Array]:
    """Joints ``[B, T, J, 3]`` → features ``[B, T-1, D]`` and the normalised joints
    ``[B, T, J, 3]`` they encode."""

def align_pose(
    gen_joints: _F32Array, pose: _F32Array, pose_mask: _BoolArray, traj: _F32Array, traj_mask: _BoolArray
) -> _F32Array:
    """Keyframe poses ``[B, T, J, 3]`` placed onto the trajectory or the generated root."""

def skating_ratio(joints: _F32Array, skeleton_name: str, lengths: list[int] | None = None) -> _F64Array:
    """Foot-skating ratio per sequence ``[B]``."""

def control_errors(joints: _F32Array, hint: _F32Array, mask: _BoolArray, skeleton_name: str) -> _F64Array:
    """Control error rows ``[B, 5]``: traj fail 20/50 cm, keypoint fail 20/50 cm, mean error."""

def pose_dist(joints: _F32Array, poses: _F32Array, pose_mask: _BoolArray, skeleton_name: str) -> _F64Array:
    """Pose Dist per sequence ``[B]`` (m)."""

def guidance_loss_grad(
    z: _F32Array, mean: _F32Array, std: _F32Array, traj: _F32Array, traj_mask: _BoolArray,
    pose: _F32Array, pose_mask: _BoolArray, skeleton_name: str, pose_joint_mask: _BoolArray | None = None,
    world_path: _F32Array | None = None, world_path_mask: _BoolArray | None = None,
    body_path: _F32Array | None = None, body_path_mask: _BoolArray | None = None,
) -> tuple[_F32Array, _F32Array, _F32Array, _F32Array]:
    """``(l_traj [B], l_pose [B], alpha [B], grad [B, T, D])`` of the Motion Optimization
    loss; ``pose_joint_mask`` ``[B, T, J]`` picks the joints of each keyframe that count;
    ``world_path``/``body_path`` ``[B, T, J, 3]`` with their masks ``[B, T, J]`` are joint
    targets in the world and the body frame, counted with the trajectory in ``l_traj``."""

def joint_loss_grad(
    z: _F32Array, mean: _F32Array, std: _F32Array, hint: _F32Array, mask: _BoolArray, skeleton_name: str
) -> tuple[_F32Array, _F32Array]:
    """``(loss [B], grad [B, T, D])`` of OmniControl's joint-position guidance loss."""

def guidance_descend(
    z: _F32Array, mean: _F32Array, std: _F32Array, traj: _F32Array, traj_mask: _BoolArray,
    pose: _F32Array, pose_mask: _BoolArray, skeleton_name: str, step: _F32Array,
    precondition: _F32Array | None, iters: int, anneal: bool, smooth_frames: float = 0.0,
    pose_joint_mask: _BoolArray | None = None,
    world_path: _F32Array | None = None, world_path_mask: _BoolArray | None = None,
    body_path: _F32Array | None = None, body_path_mask: _BoolArray | None = None,
) -> tuple[_F32Array, _F32Array]:
    """``iters`` descent steps on ``z`` (in place) toward IKMo's objective; returns
    ``(l_traj [B], l_pose [B])`` at the last iterate evaluated."""

def joint_descend(
    z: _F32Array, mean: _F32Array, std: _F32Array, hint: _F32Array, mask: _BoolArray, skeleton_name: str,
    step: _F32Array, iters: int, anneal: bool, smooth_frames: float = 0.0,
) -> _F32Array:
    """``iters`` descent steps on ``z`` (in place) toward OmniControl's joint objective;
    returns the loss ``[B]`` at the last iterate evaluated."""

def plant_descend(
    legs: _F32Array, planted: _BoolArray, rest: _F32Array, movable: _BoolArray, joints_per_leg: int,
    step: float, bone_weight: float, iters: int,
) -> None:
    """Foot planting's descent on ``legs [B, T, S*L*3]`` (metres) in place: ``planted
    [B, T-1, S]`` held transitions, ``rest [B, S*(L-1)]`` bone lengths, ``movable [B, T]``."""

def num_threads() -> int:
    """Number of rayon worker threads the kernels use."""
