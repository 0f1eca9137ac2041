"""Feature hints: the controls written in the model's own output space, frame by frame.

A trajectory is world positions, but the features the denoiser predicts are the root's
rotation velocity, its velocity in the body's heading frame and its height, and the joints in
that heading frame. Turning one into the other takes a heading integrated over all earlier
frames, which a per-frame encoder cannot do and a zero-started ControlNet learns over tens of
thousands of steps. These hints do it analytically: per frame, the root features that walk
the given path (linear between sparse points) facing its direction of travel, corrected to the
facings of the keyframe poses (and of ``Controls.facing``), and at keyframes the pose's joints
in its own facing frame, the ``ric`` features. All of it normalised with the model's
statistics, so that where the controls decide a feature the hint *is* that feature.

Conventions (checked against ``recover_from_ric``): the root quaternion's half-angle ``a``
turns the body by ``-2a`` about +Y, so a facing ``phi`` (radians, 0 faces +Z, atan2 of the
forward vector's x and z) is ``a = -phi / 2``; frame ``t`` moves by the velocity stored at
``t - 1`` turned by ``a(t)``; the first frame has ``a = 0``.
"""

from __future__ import annotations

import math

import torch

from ikmo.control import Controls, interpolate_path
from ikmo.skeleton import Skeleton

#: Below this path speed (metres per second) the direction of travel says nothing about facing.
TURN_SPEED = 0.5


#: Frames (standard deviation) over which the direction of travel is smoothed.
TURN_SIGMA = 10.0


def _gaussian(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """``x [B, N, C]`` smoothed along N by a Gaussian (edges held)."""
    radius = int(3 * sigma)
    if x.shape[1] < 2 or radius < 1:
        return x
    offsets = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = (kernel / kernel.sum()).expand(x.shape[-1], 1, -1)
    padded = torch.nn.functional.pad(x.transpose(1, 2), (radius, radius), mode="replicate")
    return torch.nn.functional.conv1d(padded, kernel, groups=x.shape[-1]).transpose(1, 2)


#: Seconds a turn asked by a facing target (``Controls.facing``) takes: the body turns in the last
#: of these before the target, not all the way from the anchor before it (a walk asked to face the
#: camera at 3 s should walk ahead until shortly before, as a person turning would).
FACING_TURN_SECONDS = 1.0


#: Seconds between the given points that bracket a frame at which the span channel saturates.
SPAN_SECONDS = 4.0


def hint_dim(n_joints: int) -> int:
    """Channels of :func:`feature_hints`: root features (4), ``ric`` (3(J-1)), the per-joint
    keyframe mask (J-1), then the flags: the trajectory's and the keyframe's validity, the gap
    to the nearest trajectory point, whether the frame lies between the path's start and its
    last given point (after it the root hint only stands still), the span between the given
    points around the frame, and last whether the motion has a trajectory at all."""
    return 4 + 3 * (n_joints - 1) + (n_joints - 1) + 6


def hint_parts(hint: torch.Tensor, n_joints: int) -> dict[str, torch.Tensor]:
    """The named channels of a :func:`feature_hints` tensor."""
    r = 4 + 3 * (n_joints - 1)
    return {"root": hint[..., :4], "ric": hint[..., 4:r], "joint_mask": hint[..., r : r + n_joints - 1],
            "flags": hint[..., r + n_joints - 1 :], "inside": hint[..., -3:-2], "span": hint[..., -2:-1],
            "path_given": hint[..., -1:]}  # fmt: skip


def _wrap(angle: torch.Tensor) -> torch.Tensor:
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def pose_facing(poses: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """``[..., J, 3]`` poses → their facing ``[...]`` from hips and shoulders (HumanML3D's
    ``across`` vector, the forward direction is up × across): ``agents.geometry.facing_yaw``
    batched in torch."""
    r_hip, l_hip, sdr_r, sdr_l = skeleton.face_joints
    across = (poses[..., r_hip, :] - poses[..., l_hip, :]) + (poses[..., sdr_r, :] - poses[..., sdr_l, :])
    return torch.atan2(across[..., 2], -across[..., 0])


def _turn(x: torch.Tensor, z: torch.Tensor, half_angle: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World ``(x, z)`` into the heading frame of ``a``: the inverse of ``unrotate_yaw``."""
    c, s = torch.cos(2 * half_angle), torch.sin(2 * half_angle)
    return x * c + z * s, -x * s + z * c


def hint_heading(controls: Controls, path: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """``[B, T]`` facings: the path's turns where it moves faster than :data:`TURN_SPEED`
    (0 at the first frame), shifted to meet every keyframe's and given facing, linearly
    between them."""
    b, t, _ = path.shape
    step = path[:, 1:] - path[:, :-1]
    speed = step[..., [0, 2]].norm(dim=-1) * skeleton.fps / skeleton.units_per_metre  # [B, T-1]
    # The direction of travel of the smoothed path: the pelvis sways a few centimetres to each
    # side per step, which would turn a raw tangent by 10-20 degrees every step (the features'
    # heading is the body's facing, itself smoothed). A step lasts about 10 frames: a sigma of 10
    # takes that sway away (a sigma of 5 leaves the rotation velocity 35 % further from the features).
    smooth = _gaussian(step[..., [0, 2]], TURN_SIGMA)
    travel = torch.atan2(smooth[..., 0], smooth[..., 1])
    moving = speed > TURN_SPEED
    turn = _wrap(travel[:, 1:] - travel[:, :-1]) * (moving[:, 1:] & moving[:, :-1])
    # Frame t faces the step it takes (t to t + 1); the last frame keeps the last step's facing.
    turned = torch.cat([torch.zeros(b, 1, dtype=path.dtype, device=path.device), turn.cumsum(1)], dim=1)  # [B, T-1]
    from_path = torch.cat([turned, turned[:, -1:]], dim=1)  # [B, T]
    anchors = torch.zeros(b, t, dtype=path.dtype, device=path.device)
    anchored = torch.zeros(b, t, dtype=torch.bool, device=path.device)
    face_joints = list(skeleton.face_joints)
    keyframe = controls.pose_mask & controls.joint_mask[..., face_joints].all(-1)
    anchors = torch.where(keyframe, pose_facing(controls.poses, skeleton), anchors)
    anchored |= keyframe
    if controls.facing is not None and controls.facing_mask is not None:
        anchors = torch.where(controls.facing_mask, controls.facing.to(path.dtype), anchors)
        anchored |= controls.facing_mask
    anchored[:, 0] = True  # the features' first frame faces +Z, whatever is asked of it
    anchors[:, 0] = 0.0
    # The shift at each anchor, unwrapped along time so a turn through ±pi stays one turn.
    shift = _unwrap_along(_wrap(anchors - from_path) * anchored, anchored)
    turn_at = None if controls.facing_mask is None else controls.facing_mask & ~keyframe
    return from_path + _shift_between(shift, anchored, turn_at, FACING_TURN_SECONDS * skeleton.fps)


def _shift_between(shift: torch.Tensor, anchored: torch.Tensor, turn_at: torch.Tensor | None, turn_frames: float) -> torch.Tensor:
    """``[B, T]``: the anchors' heading shifts between them, linearly, held after the last; into
    an anchor of ``turn_at`` the shift changes only over the last ``turn_frames`` before it, eased
    in and out (smoothstep), so the body turns there instead of all along the gap."""
    t = anchored.shape[1]
    frame, lo, hi, _, _ = _neighbours(anchored)
    hi = torch.where(hi < t, hi, lo)
    span = (hi - lo).clamp(min=1).to(shift.dtype)
    w = ((frame - lo).to(shift.dtype) / span).clamp(0, 1)
    if turn_at is not None:
        ramp = span.clamp(max=turn_frames)
        late = ((frame - (hi - ramp)).to(shift.dtype) / ramp).clamp(0, 1)
        eased = late * late * (3 - 2 * late)
        w = torch.where(torch.gather(turn_at, 1, hi), eased, w)
    return torch.gather(shift, 1, lo) * (1 - w) + torch.gather(shift, 1, hi) * w


def _neighbours(mask: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Per frame of ``mask [B, T]``: the frame index, the last set frame at or before it, the
    first at or after it, the last strictly before and the first strictly after (-1 and T where
    there is none)."""
    t = mask.shape[1]
    frame = torch.arange(t, device=mask.device).expand_as(mask)
    last_le = torch.where(mask, frame, torch.full_like(frame, -1)).cummax(1).values
    first_ge = torch.where(mask, frame, torch.full_like(frame, t)).flip(1).cummin(1).values.flip(1)
    prev_lt = torch.cat([torch.full_like(frame[:, :1], -1), last_le[:, :-1]], dim=1)
    next_gt = torch.cat([first_ge[:, 1:], torch.full_like(frame[:, :1], t)], dim=1)
    return frame, last_le, first_ge, prev_lt, next_gt


def spline_path(points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``points [B, T, 3]`` given where ``mask [B, T]`` → a path through them with a continuous
    velocity: x and z on a cubic Hermite curve between consecutive given points, each point's
    tangent the chord between its neighbours (Catmull-Rom on frame times; one-sided at the ends),
    y linear (a curve would bob the pelvis between sparse points); held before the first and
    after the last point, zeros where none is given. ``interpolate_path`` is the linear one."""
    b, t, _ = points.shape
    linear, _ = interpolate_path(points, mask)
    frame, last_le, first_ge, prev_lt, next_gt = _neighbours(mask)
    a = torch.where(prev_lt >= 0, prev_lt, frame)
    c = torch.where(next_gt < t, next_gt, frame)

    def at(idx: torch.Tensor) -> torch.Tensor:
        return torch.gather(points, 1, idx.clamp(0, t - 1)[..., None].expand(b, t, 3))

    tangent = (at(c) - at(a)) / (c - a).clamp(min=1)[..., None].to(points.dtype)  # per frame, at given frames
    inside = (last_le >= 0) & (first_ge < t) & (last_le != first_ge)
    lo, hi = last_le.clamp(min=0), first_ge.clamp(max=t - 1)
    h = (hi - lo).clamp(min=1).to(points.dtype)[..., None]
    s = ((frame - lo).to(points.dtype)[..., None] / h).clamp(0, 1)
    m_lo = torch.gather(tangent, 1, lo[..., None].expand(b, t, 3))
    m_hi = torch.gather(tangent, 1, hi[..., None].expand(b, t, 3))
    s2, s3 = s * s, s * s * s
    curve = (2 * s3 - 3 * s2 + 1) * at(lo) + (s3 - 2 * s2 + s) * h * m_lo + (-2 * s3 + 3 * s2) * at(hi) + (s3 - s2) * h * m_hi
    out = linear.clone()
    xz = inside[..., None] & torch.tensor([True, False, True], device=points.device)
    return torch.where(xz, curve, out)


def _bracket(anchored: torch.Tensor, fps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Per frame of ``anchored [B, T]`` (the given points and the start): whether it lies
    between two of them (the last one included), and the seconds between those two over
    :data:`SPAN_SECONDS`, at most 1 (0 outside, where the inside flag already says it): how
    much the root hint there knows."""
    t = anchored.shape[1]
    frame, prev, nxt, prev_before, next_after = _neighbours(anchored)
    inside = (prev >= 0) & (nxt < t)
    # A given frame's own span is the longer of its two sides: the hint's velocity there comes
    # from both.
    lo = torch.where(anchored & (prev_before >= 0), prev_before, prev)
    hi = torch.where(anchored & (next_after < t), next_after, nxt)
    frames = torch.where(anchored, torch.maximum(frame - lo, hi - frame), hi - lo)
    span = (frames / (fps * SPAN_SECONDS)).clamp(max=1.0) * inside
    return inside, span


def _unwrap_along(shift: torch.Tensor, anchored: torch.Tensor) -> torch.Tensor:
    """Each anchor's shift moved by whole turns to within pi of the anchor before it (at the
    anchored frames; frame 0 must be one)."""
    t = shift.shape[1]
    frame = torch.arange(t, device=shift.device).expand_as(anchored)
    last = torch.where(anchored, frame, torch.full_like(frame, -1)).cummax(1).values
    prev = torch.cat([torch.zeros_like(last[:, :1]), last[:, :-1]], dim=1)
    step = _wrap(shift - torch.gather(shift, 1, prev)) * anchored
    step[:, 0] = shift[:, 0]
    return step.cumsum(1)


def feature_hints(
    controls: Controls, skeleton: Skeleton, mean: torch.Tensor, std: torch.Tensor, path: str = "linear"
) -> torch.Tensor:
    """``[B, T, hint_dim(J)]``: see the module docstring; zero where nothing is given. ``path``:
    how the root goes between given points, ``"linear"`` or ``"spline"`` (:func:`spline_path`)."""
    if path not in ("linear", "spline"):
        raise ValueError(f"hint path: expected 'linear' or 'spline', got {path!r}")
    j = skeleton.n_joints
    dtype = controls.traj.dtype
    tm = controls.traj_mask
    has_path = tm.any(1, keepdim=True).expand_as(tm)  # [B, T]
    # The features' root starts at the origin (x = z = 0) on frame 0: a path given from a later
    # frame on starts there too, at the height of its first point, so the root it integrates to
    # reaches every given point.
    first = torch.gather(controls.traj, 1, tm.to(torch.uint8).argmax(1)[:, None, None].expand(-1, 1, 3))[:, 0]
    start = torch.stack([torch.zeros_like(first[:, 0]), first[:, 1], torch.zeros_like(first[:, 0])], dim=-1)
    points = (controls.traj * tm[..., None].to(dtype)).clone()
    points[:, 0] = torch.where(tm[:, :1], points[:, 0], start)
    anchored = tm.clone()
    anchored[:, 0] |= has_path[:, 0]
    path_xyz = spline_path(points, anchored) if path == "spline" else interpolate_path(points, anchored)[0]
    _, gap = interpolate_path(controls.traj * tm[..., None].to(dtype), tm)
    facing = hint_heading(controls, path_xyz, skeleton)
    half = -facing / 2
    step = torch.diff(path_xyz, dim=1, append=path_xyz[:, -1:])  # frame t to t + 1
    next_half = torch.cat([half[:, 1:], half[:, -1:]], dim=1)
    vx, vz = _turn(step[..., 0], step[..., 2], next_half)
    rot_vel = torch.diff(half, dim=1, append=half[:, -1:])
    root = torch.stack([rot_vel, vx, vz, path_xyz[..., 1]], dim=-1)
    mean, std = mean.to(dtype), std.to(dtype)
    root = (root - mean[:4]) / std[:4] * has_path[..., None].to(dtype)

    pm = controls.pose_mask
    joint_mask = controls.joint_mask[:, :, 1:] & pm[..., None]  # [B, T, J-1]
    own = -pose_facing(controls.poses, skeleton) / 2
    local = controls.poses[:, :, 1:] - controls.poses[:, :, :1]
    x, z = _turn(local[..., 0], local[..., 2], own[..., None])
    ric = torch.stack([x, controls.poses[:, :, 1:, 1], z], dim=-1)  # heights stay absolute, as ric
    span = slice(4, 4 + 3 * (j - 1))
    ric = (ric.flatten(2) - mean[span]) / std[span]
    ric = ric * joint_mask.repeat_interleave(3, dim=-1).to(dtype)
    seconds = (gap.to(dtype) / skeleton.fps).clamp(max=1.0) * has_path.to(dtype)
    inside, span = _bracket(anchored, skeleton.fps)
    flags = torch.stack([tm.to(dtype), pm.to(dtype), seconds, inside.to(dtype), span.to(dtype), has_path.to(dtype)], dim=-1)
    return torch.cat([root, ric, joint_mask.to(dtype), flags], dim=-1)
