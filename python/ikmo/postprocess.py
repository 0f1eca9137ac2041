"""Foot clean-up: pin feet that are in contact with the ground, re-solving the legs by
two-bone inverse kinematics so the pelvis path (the controls) stays exactly where it is.

Diffusion models predict foot-contact labels (feature dims 259:263) alongside the motion,
but the recovered joints of a small model often let a planted foot drift. For each contact
segment the foot is held at its mean position, blended in and out over a few frames; the
knee moves to keep the thigh and shin lengths, in the plane the original knee chose.

Then (``smoothing`` > 0, :func:`smooth_legs`) the legs are smoothed over time: the pinning keeps
the sampler's jitter in the feet's height and in the foot's own angle, and its linear blends and
the knee solve add more (on the validation split the finished motions' feet had 4x the real
motions' jerk and the knees 3x, the rest of the body under 1x).

Last (:func:`keep_feet_above_floor`), no foot joint is left under the floor: the sampler's toe
sweeps a few centimetres through it at toe-off, and a pelvis pinned lower than the body stands
sinks the planted feet; the leg is bent up instead, the pelvis kept.
"""

from __future__ import annotations

import numpy as np

from ikmo.agents.geometry import normalize
from ikmo.skeleton import HUMANML3D, Skeleton, resolve
from ikmo.smoothing import HELD_WEIGHT, check_strength, smooth_keeping_side, whittaker

# HumanML3D legs: (hip, knee, ankle, toe) per side, and the contact feature of the ankle.
LEGS = {"left": (1, 4, 7, 10), "right": (2, 5, 8, 11)}
CONTACT_COLUMNS = {"left": (0, 1), "right": (2, 3)}  # ankle, toe columns of the contact features
#: Share of a leg's full length (thigh + shin) the clean-up may stretch it to: a straight leg
#: has no knee direction to solve.
REACH_SHARE = 0.999
#: Width (frames, Gaussian σ) over which :func:`keep_feet_above_floor` fades a foot's lift in
#: and out around the frames under the floor: 0.15 s, so a lift of a few centimetres at
#: toe-off is a slightly higher swing, not a pop.
FLOOR_SIGMA_FRAMES = 3.0
#: Data weight of a low foot's horizontal position in :func:`smooth_legs` (a free entry has
#: 1): the swing is smoothed, a foot on the ground stays where the pinning put it. Picked on
#: the validation split (24 motions): at 1 the skating ratio rose from 0.124 to 0.144, at 300
#: to 0.131, with the jerk 1.0x and 1.02x the real motions'.
LOW_FOOT_WEIGHT = 300.0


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


def _reachable_weights(start: np.ndarray, goal: np.ndarray, hip: np.ndarray, reach: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per frame the largest blend weight ``≤ weight [N]`` whose ankle target
    ``start + w (goal − start)`` (``[N, 3]`` each) the leg can still reach from ``hip [N, 3]``
    (``reach [N]``), found by bisection on all frames at once; ``w = 0``, the original ankle
    ``start``, always can. Where the pelvis has travelled too far from a pinned foot, pinning
    it fully would stretch the leg toward the anchor and lift the foot off the ground; the foot
    slides a little instead."""

    def reachable(w: np.ndarray) -> np.ndarray:
        return np.linalg.norm(start + w[:, None] * (goal - start) - hip, axis=-1) <= reach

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


def smooth_legs(
    joints: np.ndarray, strength: float, knee_strength: float, *, held: np.ndarray | None = None, height: float = 0.05
) -> np.ndarray:
    """``[T, 22, 3]`` the legs of ``joints`` smoothed over time, bone lengths and the pelvis kept;
    the ``held [T]`` frames (keyframes) stay exactly as they are.

    Per leg: the toe and the ankle are smoothed (Whittaker, ``strength``), a low toe's
    horizontal position weighted by :data:`LOW_FOOT_WEIGHT` so a planted foot stays planted and
    its height kept on its side of ``height`` (:func:`~ikmo.smoothing.smooth_keeping_side`, so no
    lifted frame of a moving foot is carried to the ground); the ankle is placed at the foot's
    length from the smoothed toe, toward the smoothed ankle, as far as the leg reaches; the knee
    is solved (two-bone IK), then smoothed too (``knee_strength``): near full extension the
    solved knee swings centimetres for a millimetre of hip-to-ankle distance, which gave the
    knees 3x the real motions' jerk. The smoothed knee is put back at the thigh's length from
    the hip and the ankle at the shin's from it, toward its target."""
    out = np.array(joints, np.float64, copy=True)
    frames = out.shape[0]
    if frames < 4:
        return out.astype(np.float32)
    kept = np.zeros(frames, bool) if held is None else np.asarray(held, bool)
    kept_weights = np.where(kept, HELD_WEIGHT, 1.0)  # the data weights of a joint smoothed with only the held frames fixed
    for hip, knee, ankle, toe in LEGS.values():
        low = out[:, toe, 1] < height
        toe_weights = np.ones((frames, 3))
        toe_weights[:, 0] = toe_weights[:, 2] = np.where(low, LOW_FOOT_WEIGHT, 1.0)
        toe_weights[kept] = HELD_WEIGHT
        toe_goal = whittaker(out[:, toe], toe_weights, strength)
        toe_goal[:, 1] = smooth_keeping_side(out[:, toe, 1], toe_weights[:, 1], strength, height)
        thigh = np.linalg.norm(out[:, knee] - out[:, hip], axis=-1, keepdims=True)
        shin = np.linalg.norm(out[:, ankle] - out[:, knee], axis=-1, keepdims=True)
        foot = np.linalg.norm(out[:, toe] - out[:, ankle], axis=-1, keepdims=True)
        ankle_goal = toe_goal + foot * normalize(whittaker(out[:, ankle], kept_weights, strength) - toe_goal)
        w = _reachable_weights(out[:, ankle], ankle_goal, out[:, hip], REACH_SHARE * (thigh + shin)[:, 0],
                               np.where(kept, 0.0, 1.0))
        target = out[:, ankle] + w[:, None] * (ankle_goal - out[:, ankle])
        toe_goal = out[:, toe] + w[:, None] * (toe_goal - out[:, toe])
        new_knee, new_ankle = two_bone_ik(out[:, hip], out[:, knee], out[:, ankle], target)
        new_toe = new_ankle + foot * normalize(toe_goal - new_ankle)
        if knee_strength > 0:
            smooth_knee = out[:, hip] + thigh * normalize(whittaker(new_knee, kept_weights, knee_strength) - out[:, hip])
            smooth_ankle = smooth_knee + shin * normalize(target - smooth_knee)
            smooth_toe = smooth_ankle + foot * normalize(toe_goal - smooth_ankle)
            # The smoothed knee moves the ankle off its target by millimetres; where that would
            # carry the toe across the ground line, the frame keeps the solved knee.
            ok = ((smooth_toe[:, 1] < height) == low)[:, None]
            new_knee, new_ankle, new_toe = (np.where(ok, a, b) for a, b in
                                            ((smooth_knee, new_knee), (smooth_ankle, new_ankle), (smooth_toe, new_toe)))
        # A leg at its reach (blend weight under 1) can still put the toe across: that frame stays.
        move = ~kept & ((new_toe[:, 1] < height) == low)
        out[move, knee], out[move, ankle], out[move, toe] = new_knee[move], new_ankle[move], new_toe[move]
    return out.astype(np.float32)


def floor_lift(depth: np.ndarray, sigma: float = FLOOR_SIGMA_FRAMES) -> np.ndarray:
    """``[T]`` a smooth lift at least ``depth [T]`` (≥ 0) on every frame: the upper envelope of
    one Gaussian bump per frame, as high as that frame's depth (so a run of sunk frames gets
    its deepest frame's lift on a plateau, and the lift fades over about 3σ on either side)."""
    depth = np.maximum(np.asarray(depth, np.float64), 0.0)
    lift = np.zeros_like(depth)
    t = np.arange(len(depth))
    for s in np.flatnonzero(depth > 0):
        lift = np.maximum(lift, depth[s] * np.exp(-((t - s) ** 2) / (2 * sigma**2)))
    return lift


def keep_feet_above_floor(
    joints: np.ndarray, *, fixed: np.ndarray | None = None, floor: float = 0.0, blend: int = 3, sigma: float = FLOOR_SIGMA_FRAMES
) -> np.ndarray:
    """``[T, 22, 3]`` the motion with no ankle or toe under the floor ``y = floor``: per leg, the
    depth of its lower foot joint below the floor becomes a smooth lift (:func:`floor_lift`),
    and the foot is raised by it, the ankle by two-bone IK from the hip (the knee bends, the
    bone lengths and the pelvis stay) and the toe with the foot's own offset, so the foot keeps
    its angle and a planted foot does not slide. The ``fixed [T]`` frames (keyframes, leg
    path targets) are left exactly as they are: a keyframe's pose is the user's, floor and
    all. Within ``blend`` frames of one (:func:`held_weights`) the smooth lift fades out and
    a foot is lifted only as far as it is under the floor."""
    out = np.array(joints, np.float64, copy=True)
    frames = out.shape[0]
    hold = held_weights(frames, fixed, blend)
    for hip, knee, ankle, toe in LEGS.values():
        depth = floor - np.minimum(out[:, ankle, 1], out[:, toe, 1])
        if not np.any(depth > 0):
            continue
        # Near a fixed frame the smooth lift fades out; the frame's own depth is still lifted, so
        # only the fixed frames themselves can stay under the floor.
        lift = np.where(hold > 0, np.maximum(floor_lift(depth, sigma) * hold, depth), 0.0)
        t = np.flatnonzero(lift > 0)
        foot = out[t, toe] - out[t, ankle]
        target = out[t, ankle].copy()
        target[:, 1] += lift[t]
        new_knee, new_ankle = two_bone_ik(out[t, hip], out[t, knee], out[t, ankle], target)
        out[t, knee], out[t, ankle], out[t, toe] = new_knee, new_ankle, new_ankle + foot
    return out.astype(np.float32)


def fix_foot_skating(
    joints: np.ndarray,
    contacts: np.ndarray | None = None,
    *,
    skeleton: str | Skeleton = HUMANML3D,
    height: float = 0.05,
    blend: int = 3,
    min_frames: int = 2,
    fixed: np.ndarray | None = None,
    smoothing: float = 0.0,
    knee_smoothing: float = 0.0,
    floor: float | None = 0.0,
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
    is not pulled away from a keyframe's pose and snapped back.

    ``smoothing`` and ``knee_smoothing`` > 0: the legs are then smoothed with these strengths
    (:func:`smooth_legs`; the ``fixed`` frames held). Last, every foot is lifted out of the
    floor (:func:`keep_feet_above_floor`; ``floor``: its height, None leaves the feet as they are)."""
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
            w = _reachable_weights(out[t, ankle], _blend_toes(out[t, toe], anchor, np.ones(len(t))) - foot, out[t, hip],
                                   REACH_SHARE * reach, w)
            toe_target = _blend_toes(out[t, toe], anchor, w)
            new_knee, new_ankle = two_bone_ik(out[t, hip], out[t, knee], out[t, ankle], toe_target - foot)
            out[t, knee] = new_knee
            out[t, ankle] = new_ankle
            out[t, toe] = new_ankle + foot
    if check_strength(smoothing, "foot smoothing") > 0:
        out = smooth_legs(out, smoothing, check_strength(knee_smoothing, "knee smoothing"), held=hold == 0, height=height)
    if floor is not None:
        out = keep_feet_above_floor(out, fixed=fixed, floor=floor, blend=blend)
    return np.asarray(out, np.float32)


__all__ = ["FLOOR_SIGMA_FRAMES", "LOW_FOOT_WEIGHT", "REACH_SHARE", "contact_segments", "fix_foot_skating", "floor_lift", "held_weights", "keep_feet_above_floor", "planted_frames", "smooth_legs", "two_bone_ik"]
