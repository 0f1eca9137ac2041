"""How far the stored features are from the source motion: the converter's own audit.

"Retargeted source joints" means the mapped 22 source joints after the normalisation that
HumanML3D's ``process_file`` applies before encoding, recomputed here independently in
numpy: every bone keeps its source direction and takes the target skeleton's length
(``uniform_skeleton``'s inverse-then-forward kinematics does exactly that), the root path is
scaled by the leg-length ratio, the lowest joint of the clip stands on y = 0, the first
frame's pelvis sits over the origin, and the first frame faces +Z. Decoding the features
(:func:`ikmo.kinematics.recover_joints`) must land within a tolerance of these on every frame.

Two shape measures that need no normalisation complement it: the angle between each bone's
direction in the decoded and the source joints, and how much the pose changes because bone
*lengths* change (source scaled to the target's leg length, pelvis-centred).
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np

from ikmo.data.retarget import PARENTS

_CHAINS = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21), (9, 13, 16, 18, 20))
_FACE = (2, 1, 17, 16)  # right hip, left hip, right shoulder, left shoulder


def normalise_like_humanml3d(joints: np.ndarray, target_offsets: np.ndarray) -> np.ndarray:
    """``[T, 22, 3]`` → the joints HumanML3D's features encode (see the module docstring)."""
    src = np.asarray(joints, dtype=np.float64)
    tgt_len = np.linalg.norm(np.asarray(target_offsets, dtype=np.float64), axis=-1)
    src_leg = np.linalg.norm(src[0, 5] - src[0, 2]) + np.linalg.norm(src[0, 8] - src[0, 5])
    scale = (tgt_len[5] + tgt_len[8]) / src_leg
    out = np.zeros_like(src)
    out[:, 0] = src[:, 0] * scale
    for chain in _CHAINS:
        for parent, child in itertools.pairwise(chain):
            bone = src[:, child] - src[:, parent]
            bone /= np.linalg.norm(bone, axis=-1, keepdims=True)
            out[:, child] = out[:, parent] + tgt_len[child] * bone
    out[..., 1] -= out[..., 1].min()
    out -= out[0, 0] * np.array([1.0, 0.0, 1.0])
    r_hip, l_hip, r_sdr, l_sdr = _FACE
    across = (out[0, r_hip] - out[0, l_hip]) + (out[0, r_sdr] - out[0, l_sdr])
    across /= np.linalg.norm(across)
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    forward /= np.linalg.norm(forward)
    c, s = forward[2], forward[0]  # rotate by -atan2(fx, fz) about Y
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    return out @ rot.T


def _yaw_rotation(angle: float) -> np.ndarray:
    """Rotation about +Y that adds ``angle`` to a direction's ``atan2(x, z)``."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _unit_bones(j: np.ndarray) -> np.ndarray:
    d = j[:, 1:] - j[:, np.array(PARENTS[1:])]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def bone_angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between each bone's direction in two ``[T, 22, 3]`` motions ``[T, 21]``, after the
    one turn about Y that best aligns ``b``'s bone directions with ``a``'s over the clip."""
    ua, ub = _unit_bones(a), _unit_bones(b)
    along = np.sum(ub[..., 0] * ua[..., 0] + ub[..., 2] * ua[..., 2])
    across = np.sum(ub[..., 2] * ua[..., 0] - ub[..., 0] * ua[..., 2])
    rot = _yaw_rotation(float(np.arctan2(across, along)))
    da, db = ua, ub @ rot.T
    cos = np.sum(da * db, axis=-1) / (np.linalg.norm(da, axis=-1) * np.linalg.norm(db, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _facing_yaw(j: np.ndarray) -> np.ndarray:
    across = (j[:, 2] - j[:, 1]) + (j[:, 17] - j[:, 16])
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    return np.arctan2(forward[:, 0], forward[:, 2])


def pose_shape_error(source: np.ndarray, decoded: np.ndarray, target_offsets: np.ndarray) -> np.ndarray:
    """Per-frame max distance ``[T]`` between pelvis-centred, facing-aligned poses, the source
    scaled to the target's leg length: what retargeting the bone lengths alone changes."""
    tgt_len = np.linalg.norm(target_offsets, axis=-1)
    src_leg = np.linalg.norm(source[0, 5] - source[0, 2]) + np.linalg.norm(source[0, 8] - source[0, 5])
    s = (source - source[:, :1]) * ((tgt_len[5] + tgt_len[8]) / src_leg)
    d = decoded - decoded[:, :1]
    out = np.empty(len(source))
    for t, (ys, yd) in enumerate(zip(_facing_yaw(source), _facing_yaw(decoded), strict=True)):
        out[t] = np.linalg.norm(s[t] @ _yaw_rotation(float(yd - ys)).T - d[t], axis=-1).max()
    return out


@dataclass(frozen=True)
class ClipAudit:
    """Worst-frame numbers for one clip (metres, degrees)."""

    max_joint_error_m: float  # decoded features vs normalised retargeted source joints
    max_bone_angle_deg: float  # decoded vs source bone directions
    max_length_retarget_shift_m: float  # informational: pose change from new bone lengths

    def to_dict(self) -> dict[str, float]:
        return {k: round(float(v), 6) for k, v in asdict(self).items()}


def audit_clip(
    source_joints: np.ndarray, features: np.ndarray, target_offsets: np.ndarray, decoded: np.ndarray | None = None
) -> ClipAudit:
    """Decode ``features [T-1, 263]`` (or take ``decoded``) and compare with the source clip ``[T, 22, 3]``."""
    if decoded is None:
        from ikmo.kinematics import recover_joints

        decoded = recover_joints(features)
    decoded = np.asarray(decoded, dtype=np.float64)
    expected = normalise_like_humanml3d(source_joints, target_offsets)[: len(decoded)]
    err = float(np.linalg.norm(decoded - expected, axis=-1).max())
    angles = float(bone_angles_deg(decoded, source_joints[: len(decoded)]).max())
    shift = float(pose_shape_error(source_joints[: len(decoded)], decoded, target_offsets).max())
    return ClipAudit(err, angles, shift)
