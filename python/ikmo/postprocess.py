"""Foot clean-up: pin feet that are in contact with the ground, re-solving the legs by
two-bone inverse kinematics so the pelvis path (the controls) stays exactly where it is.

Diffusion models predict foot-contact labels (feature dims 259:263) alongside the motion,
but the recovered joints of a small model often let a planted foot drift. For each contact
segment the foot is held at its mean position, blended in and out over a few frames; the
knee moves to keep the thigh and shin lengths, in the plane the original knee chose.
"""

from __future__ import annotations

import numpy as np

from ikmo.skeleton import HUMANML3D, Skeleton, resolve

# HumanML3D legs: (hip, knee, ankle, toe) per side, and the contact feature of the ankle.
LEGS = {"left": (1, 4, 7, 10), "right": (2, 5, 8, 11)}
CONTACT_COLUMNS = {"left": (0, 1), "right": (2, 3)}  # ankle, toe columns of the contact features


def contact_segments(contact: np.ndarray, min_frames: int = 2) -> list[tuple[int, int]]:
    """``[start, stop)`` runs of True at least ``min_frames`` long."""
    runs, start = [], None
    for t, on in enumerate(np.append(contact, False)):
        if on and start is None:
            start = t
        elif not on and start is not None:
            if t - start >= min_frames:
                runs.append((start, t))
            start = None
    return runs


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New (knee, ankle) reaching ``target`` from ``hip`` with the original bone lengths, the
    knee kept in the plane through the hip, the target and the original knee. Each argument
    is one point ``[3]`` or one per frame ``[N, 3]``."""
    if np.ndim(hip) == 1:
        k, a = two_bone_ik(*(np.asarray(v, np.float64)[None] for v in (hip, knee, ankle, target)))
        return k[0], a[0]
    a = np.linalg.norm(knee - hip, axis=-1)
    b = np.linalg.norm(ankle - knee, axis=-1)
    to_target = target - hip
    d = np.linalg.norm(to_target, axis=-1)
    keep = (d < 1e-9) | (a < 1e-9) | (b < 1e-9)
    d_safe = np.where(keep, 1.0, d)
    d_clamped = np.clip(d, np.abs(a - b) + 1e-6, a + b - 1e-6)
    u = to_target / d_safe[:, None]
    pole = (knee - hip) - np.sum((knee - hip) * u, axis=-1, keepdims=True) * u
    up = np.array([0.0, 0.0, 1.0])
    straight = np.linalg.norm(pole, axis=-1) < 1e-9  # straight leg: bend forward
    pole = np.where(straight[:, None], up - (u @ up)[:, None] * u, pole)
    w = pole / np.where(keep | (np.linalg.norm(pole, axis=-1) == 0), 1.0, np.linalg.norm(pole, axis=-1))[:, None]
    a_safe = np.where(keep, 1.0, a)
    cos_alpha = (a * a + d_clamped * d_clamped - b * b) / (2 * a_safe * np.where(keep, 1.0, d_clamped))
    alpha = np.arccos(np.clip(cos_alpha, -1.0, 1.0))[:, None]
    new_knee = hip + a[:, None] * (np.cos(alpha) * u + np.sin(alpha) * w)
    new_ankle = hip + u * d_clamped[:, None]
    return np.where(keep[:, None], knee, new_knee), np.where(keep[:, None], ankle, new_ankle)


def planted_frames(joints: np.ndarray, toe: int, contact: np.ndarray | None, height: float, fps: float) -> np.ndarray:
    """Frames where a foot is on the ground: predicted contact (when given) or a low, slow toe."""
    low = joints[:, toe, 1] < height
    speed = np.zeros(len(joints))
    speed[1:] = np.linalg.norm(np.diff(joints[:, toe, [0, 2]], axis=0), axis=-1) * fps
    slow = speed < 1.0
    planted = low & slow
    if contact is not None:
        planted |= (contact > 0.5) & (joints[:, toe, 1] < 2 * height)
    return planted


def _blend_toes(toe: np.ndarray, anchor: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``[N, 3]`` toes moved ``weight [N]`` of the way to the anchor on the ground plane (heights kept)."""
    target = toe.copy()
    w = weight[:, None]
    target[:, [0, 2]] = (1 - w) * toe[:, [0, 2]] + w * anchor[[0, 2]]
    return target


def _reachable_weights(toe: np.ndarray, anchor: np.ndarray, foot: np.ndarray, hip: np.ndarray, reach: np.ndarray,
                       weight: np.ndarray) -> np.ndarray:
    """Per frame (``[N, 3]`` toes, foot offsets and hips, ``[N]`` reaches and weights) the
    largest blend weight ``≤ weight`` whose ankle target (the blended toe minus the foot's
    offset) the leg can still reach from the hip, found by bisection on all frames at once;
    ``w = 0``, the original ankle, always can. Where the pelvis has travelled too far from a
    pinned foot, pinning it fully would stretch the leg toward the anchor and lift the foot
    off the ground; the foot slides a little instead."""

    def reachable(w: np.ndarray) -> np.ndarray:
        return np.linalg.norm(_blend_toes(toe, anchor, w) - foot - hip, axis=-1) <= reach

    lo, hi = np.zeros_like(weight), weight.copy()
    done = reachable(weight)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        ok = reachable(mid)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return np.where(done, weight, lo)


def held_weights(frames: int, fixed: np.ndarray | None, blend: int) -> np.ndarray:
    """``[T]`` how much the clean-up may move each frame: 0 on ``fixed`` frames, rising
    linearly to 1 at ``blend + 1`` frames from the nearest one (all ones without any)."""
    if fixed is None or not np.any(fixed):
        return np.ones(frames)
    fixed = np.asarray(fixed, bool)
    if fixed.shape != (frames,):
        raise ValueError(f"fixed: expected [{frames}] frame flags, got {list(fixed.shape)}")
    where = np.flatnonzero(fixed)
    distance = np.abs(np.arange(frames)[:, None] - where[None]).min(axis=1)
    return np.clip(distance / (blend + 1), 0.0, 1.0)


def fix_foot_skating(
    joints: np.ndarray,
    contacts: np.ndarray | None = None,
    *,
    skeleton: str | Skeleton = HUMANML3D,
    height: float = 0.05,
    blend: int = 3,
    min_frames: int = 2,
    fixed: np.ndarray | None = None,
) -> np.ndarray:
    """Joints ``[T, 22, 3]`` with planted feet held still. ``contacts [T, 4]`` are the predicted
    contact labels (left ankle, left toe, right ankle, right toe; > 0.5 = contact); a foot also
    counts as planted when its toe is low and slow. The toe (the joint the foot-skating metric
    watches) is pinned to its mean ground position over each contact segment by moving the
    ankle with the foot's own offset and re-solving hip–knee–ankle; the pelvis never moves.
    Where the pelvis has moved out of the leg's reach of the anchor, the foot is pinned only
    as far as the leg reaches, so the clean-up never lifts a foot off the ground.

    ``fixed [T]`` marks frames that must not move (keyframes): they are left exactly as they
    are, and the pinning fades out over the ``blend`` frames before and after each, so a foot
    is not pulled away from a keyframe's pose and snapped back."""
    skel = resolve(skeleton)
    if skel.name != "humanml3d":
        raise ValueError("foot clean-up supports the HumanML3D skeleton")
    out = np.array(joints, dtype=np.float64, copy=True)
    frames = out.shape[0]
    hold = held_weights(frames, fixed, blend)
    for side, (hip, knee, ankle, toe) in LEGS.items():
        contact = None
        if contacts is not None:
            ankle_col, toe_col = CONTACT_COLUMNS[side]
            contact = np.maximum(contacts[:, ankle_col], contacts[:, toe_col])
        planted = planted_frames(out, toe, contact, height, skel.fps)
        for start, stop in contact_segments(planted, min_frames):
            anchor = out[start:stop, toe].mean(axis=0)
            lo, hi = max(0, start - blend), min(frames, stop + blend)
            t = np.arange(lo, hi)
            w = np.where(t < start, (t - lo + 1) / (start - lo + 1), np.where(t >= stop, (hi - t) / (hi - stop + 1), 1.0))
            w = w * hold[lo:hi]
            t, w = t[w > 0.0], w[w > 0.0]
            if len(t) == 0:
                continue
            # The frames of one segment are independent; a later segment's blend frames see
            # this one's result, so segments run in order.
            foot = out[t, toe] - out[t, ankle]
            reach = np.linalg.norm(out[t, knee] - out[t, hip], axis=-1) + np.linalg.norm(out[t, ankle] - out[t, knee], axis=-1)
            w = _reachable_weights(out[t, toe], anchor, foot, out[t, hip], 0.999 * reach, w)
            toe_target = _blend_toes(out[t, toe], anchor, w)
            new_knee, new_ankle = two_bone_ik(out[t, hip], out[t, knee], out[t, ankle], toe_target - foot)
            out[t, knee] = new_knee
            out[t, ankle] = new_ankle
            out[t, toe] = new_ankle + foot
    return out.astype(np.float32)


__all__ = ["contact_segments", "fix_foot_skating", "held_weights", "planted_frames", "two_bone_ik"]
