"""The finished motion: what every generation returns after the sampler, and what is written.

The sampler's features recover to joints whose bones stretch a little from frame to frame
and whose planted feet may slide. Finishing makes one motion that every output agrees on:

0. **Jitter removed** (:func:`ikmo.smoothing.smooth_held`, ``FinishOptions.smoothing`` > 0, HumanML3D):
   the recovered joints smoothed over time by a Whittaker smoother that holds the controlled
   entries (a trajectory frame's pelvis, a keyframe's joints, joint-path targets).
1. **Rigid fit** (:func:`rigid_joints`): the skeleton the data is built on (HumanML3D's
   target skeleton; for KIT, which ships none, the keyframes' own bone lengths), posed by
   forward kinematics with the rotations that best reproduce the sampled joints. Bone lengths are constant, so a BVH or
   glTF player shows exactly these joints.
2. **Keyframes reached** (:func:`snap_keyframes`): each seen bone turned to its keyframe's
   direction on the keyframe frame, the frames around following; a no-op to millimetres where
   Motion Optimization met the keyframe, and what makes a weaker guidance (the single-mechanism
   baseline) reach it. The skeleton is fitted again after it.
3. **Pelvis on its path** (:func:`pin_pelvis`): where Motion Optimization left the pelvis
   off a trajectory point, the body is translated onto it, the correction fading out over the
   neighbouring frames (``meta["pelvis_correction_m"]`` in a motion file says how far); the
   height of a keyframe's pelvis, which its pose sets, is held.
4. **Facing met** (:func:`face_headings`): on frames with a facing target the body turns about
   its pelvis to face it, the turn fading out over the frames around.
5. **Joint paths reached** (:func:`ikmo.reach.reach_paths`): each joint with a path target
   bent onto it by its limb (FABRIK, bones kept), body-frame targets placed by the pelvis and
   the sampler's heading; the skeleton fitted again and the pelvis pinned again after it.
6. **Foot clean-up** (:func:`ikmo.postprocess.fix_foot_skating`, HumanML3D): grounded feet
   pinned by two-bone IK, which keeps bone lengths; the pelvis, keyframe frames and frames
   with a path target on a leg do not move. With the jitter removal on, the legs are then
   smoothed (:func:`ikmo.postprocess.smooth_legs`: the feet at :data:`LEG_SMOOTHING` times λ, the
   knees at λ), planted feet kept where they were pinned. Last, a foot under the floor (a toe
   swept through it at toe-off, feet sunk by a pelvis pinned low) is lifted out by bending its
   knee (:func:`ikmo.postprocess.keep_feet_above_floor`), the same frames held.
7. **Features from the final joints** (:func:`features_for_joints`): the sampler's heading;
   the root velocities and height, root-relative positions and local velocities recomputed
   from the final joints in that heading; rotations and contacts from HumanML3D's
   processing of the final joints. Recovering the features gives back the joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ikmo import kinematics
from ikmo.diffusion.guidance import interpolate_sources, nearest_sources
from ikmo.export.rig import RigSkeleton, branch_rest, fit_rig, kabsch
from ikmo.postprocess import CONTACT_COLUMNS, LEGS, fix_foot_skating
from ikmo.reach import body_to_world, reach_paths
from ikmo.skeleton import Skeleton
from ikmo.smoothing import SMOOTHING, check_strength, smooth_held

#: Rounds of bending onto joint-path targets and re-fitting the rigid skeleton, until every
#: target is within the tolerance.
REACH_ROUNDS = 4
REACH_TOLERANCE_M = 0.005
#: The feet's smoothing strength in the foot clean-up, relative to the body's λ: the pinned
#: feet carried 4x the real motions' jerk, the body under 1x after step 0. Picked on the
#: validation split (24 motions; finished jerk 1.02x the real motions' at 3, 1.03x at 1; the
#: skating ratio 0.131 and 0.132, 0.124 without the legs smoothed).
LEG_SMOOTHING = 3.0
#: The joints foot clean-up moves (HumanML3D's hips, knees, ankles and toes).
LEG_JOINTS: tuple[int, ...] = tuple(sorted(j for leg in LEGS.values() for j in leg))


@dataclass(frozen=True)
class FinishOptions:
    """Which optional finishing steps run (the rigid fit and the features always do)."""

    foot_cleanup: bool = True
    # The foot clean-up's last step: lift any ankle or toe out of the floor y = 0 (flat ground,
    # as the training data's; off for a motion meant for uneven ground).
    floor: bool = True
    # λ of the jitter removal (ikmo.smoothing; HumanML3D, whose feet it can hold) and of the legs'
    # smoothing after the foot clean-up (LEG_SMOOTHING λ for the feet, λ for the knees); 0: both off.
    smoothing: float = SMOOTHING

    def __post_init__(self) -> None:
        check_strength(self.smoothing, "finish smoothing")


def rest_offsets(
    skeleton: Skeleton, joints: np.ndarray, poses: np.ndarray | None = None, seen: np.ndarray | None = None
) -> np.ndarray:
    """``[J, 3]`` the rest offsets of the rigid skeleton. Bone lengths: the dataset's target
    skeleton where it ships one (HumanML3D), else the median over the keyframe ``poses [K, J, 3]``
    (the joints in ``seen [K, J]``), over ``joints [T, J, 3]`` where no keyframe shows the bone.
    A joint with several children (pelvis, chest) carries them as one rigid shape, which differs
    from body to body (a real HumanML3D pelvis's hips point down and out, not straight out as
    the raw table has them), so that shape is fitted (:func:`~ikmo.export.rig.branch_rest`) to
    the keyframes that show all of it, which are the poses the motion must show, or to the
    motion when none does."""
    joints = np.asarray(joints, np.float64)
    if poses is None:
        poses = np.zeros((0, *joints.shape[1:]))
    poses = np.asarray(poses, np.float64)
    seen = np.ones(poses.shape[:2], bool) if seen is None else np.asarray(seen, bool)

    def frames_showing(parts: list[int]) -> np.ndarray:
        rows = seen[:, parts].all(axis=1)
        return poses[rows] if rows.any() else joints

    parents = np.asarray(skeleton.parents)
    lengths = np.zeros(len(parents))
    if skeleton.target_offsets is not None:
        lengths = np.linalg.norm(np.asarray(skeleton.target_offsets, np.float64), axis=-1)
    else:
        for j in np.flatnonzero(parents >= 0):
            source = frames_showing([j, int(parents[j])])
            lengths[j] = np.median(np.linalg.norm(source[:, j] - source[:, parents[j]], axis=-1))
    raw = np.asarray(skeleton.raw_offsets, np.float64)
    norms = np.linalg.norm(raw, axis=-1, keepdims=True)
    offsets = np.where(norms > 0, raw / np.maximum(norms, 1e-12), 0.0) * lengths[:, None]
    for j in range(len(parents)):
        kids = np.flatnonzero(parents == j)
        if len(kids) >= 2:
            source = frames_showing([j, *kids.tolist()])
            offsets[kids] = branch_rest(source[:, kids] - source[:, j : j + 1], offsets[kids])
    return offsets


def rigid_joints(
    joints: np.ndarray, skeleton: Skeleton, poses: np.ndarray | None = None, seen: np.ndarray | None = None
) -> np.ndarray:
    """``[T, J, 3]`` the rigid skeleton of :func:`rest_offsets` fitted to ``joints`` and posed
    by forward kinematics, every bone at its rest length on every frame.

    The pelvis is placed where its children (hips, spine) put it: the rigid transform of the
    rest pelvis that best fits them (Procrustes). The sampler's pelvis comes from integrated
    velocities that Motion Optimization moves slowly, its children from root-relative positions
    that it moves at once, so where the two disagree (a keyframe met by every joint but the
    pelvis) the children are right; elsewhere the two agree to millimetres. The motion is then
    moved as a whole so it starts where the sampler's did (above the origin)."""
    joints = np.array(joints, np.float64, copy=True)
    offsets = rest_offsets(skeleton, joints, poses, seen)
    kids = np.flatnonzero(np.asarray(skeleton.parents) == 0)
    rest = offsets[kids] - offsets[kids].mean(axis=0)
    centre = joints[:, kids].mean(axis=1)
    rotation = kabsch(rest, joints[:, kids] - centre[:, None])
    start = joints[0, 0].copy()
    joints[:, 0] = centre - rotation @ offsets[kids].mean(axis=0)
    tree = RigSkeleton.from_table(skeleton.joint_names, skeleton.parents, offsets, skeleton.chains, tpose=False)
    rig = fit_rig(joints, tree, np.linalg.norm(offsets, axis=-1), fit_branches=False)
    out = rig.joint_positions()
    out[..., [0, 2]] += (start - out[0, 0])[[0, 2]]
    return out.astype(np.float32)


#: Width (frames, Gaussian σ) over which a pelvis correction fades out around its trajectory
#: frame: 0.5 s, so a correction of a few centimetres reads as a slightly different path, not a jump.
PIN_SIGMA_FRAMES = 10.0


def spread(corrections: np.ndarray, marked: np.ndarray, sigma: float = PIN_SIGMA_FRAMES) -> np.ndarray:
    """``corrections [T, ...]`` given on the ``marked [T]`` frames, carried to every frame as
    Motion Optimization spreads its updates: a marked frame keeps its own, a frame between
    follows the nearest marked frame on each side (linear interpolation damped by a Gaussian of
    the distance), frames further than 3σ from any get none."""
    marked = np.asarray(marked, bool)
    if not marked.any():
        return np.zeros_like(corrections)
    flat = np.where(marked.reshape(-1, *[1] * (corrections.ndim - 1)), corrections, 0.0).reshape(len(marked), -1)
    sources = nearest_sources(torch.from_numpy(marked)[None], math.ceil(3 * sigma), sigma)
    return interpolate_sources(torch.from_numpy(flat)[None], *sources)[0].numpy().reshape(corrections.shape)


def snap_keyframes(
    joints: np.ndarray,
    skeleton: Skeleton,
    poses: np.ndarray,
    pose_mask: np.ndarray,
    joint_mask: np.ndarray | None = None,
    traj: np.ndarray | None = None,
    traj_mask: np.ndarray | None = None,
) -> np.ndarray:
    """``[T, J, 3]`` the motion bent onto its keyframes: on a keyframe frame every seen bone takes
    the keyframe pose's direction and the pelvis its Align placement, and the frames around
    follow (:func:`spread`). Bones keep their lengths. Where Motion Optimization met the
    keyframe this moves millimetres; where it did not (the single-mechanism baseline), the pose
    is reached anyway, over about a second of motion on either side."""
    joints = np.asarray(joints, np.float64)
    keys = np.asarray(pose_mask, bool)
    if not keys.any():
        return joints.astype(np.float32)
    frames, n_joints, _ = joints.shape
    seen = np.ones((frames, n_joints), bool) if joint_mask is None else np.asarray(joint_mask, bool)
    if traj is None or traj_mask is None:
        traj, traj_mask = np.zeros((frames, 3)), np.zeros(frames, bool)
    placed = np.asarray(kinematics.align_pose(joints.astype(np.float32), poses, keys, traj, traj_mask), np.float64)
    parents = np.asarray(skeleton.parents)
    child = np.flatnonzero(parents >= 0)

    def directions(x: np.ndarray) -> np.ndarray:
        bone = x[:, child] - x[:, parents[child]]
        return bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-12)

    current = directions(joints)
    wanted = np.where((seen[:, child] & seen[:, parents[child]])[..., None], directions(placed), current)
    bent = current + spread(wanted - current, keys)
    bent /= np.maximum(np.linalg.norm(bent, axis=-1, keepdims=True), 1e-12)
    lengths = np.linalg.norm(joints[:, child] - joints[:, parents[child]], axis=-1)
    out = np.empty_like(joints)
    out[:, 0] = joints[:, 0] + spread(placed[:, 0] - joints[:, 0], keys)
    for k, j in enumerate(child):  # parents come first (the tables are topologically sorted)
        out[:, j] = out[:, parents[j]] + lengths[:, k, None] * bent[:, k]
    return out.astype(np.float32)


def pin_pelvis(
    joints: np.ndarray, traj: np.ndarray, traj_mask: np.ndarray, sigma: float = PIN_SIGMA_FRAMES, held: np.ndarray | None = None
) -> np.ndarray:
    """``[T, J, 3]`` the motion translated frame by frame so the pelvis lands on every
    trajectory point: each controlled frame moves by its own miss, the frames between follow
    the nearest controlled frame on each side (linear interpolation damped by a Gaussian of the
    distance, as Motion Optimization spreads its updates), frames further than 3σ from any stay.
    The ``held [T]`` frames (keyframes whose pose places the pelvis) keep their height: a
    keyframe's pose fixes how high the pelvis is (Align keeps the pose's own height), so the
    vertical correction of the trajectory points around stops there instead of lifting a
    crouch off the floor. Translations keep bone lengths and poses; the foot clean-up after
    it re-plants the feet."""
    traj_mask = np.asarray(traj_mask, bool)
    miss = np.where(traj_mask[:, None], np.asarray(traj, np.float64) - joints[:, 0], 0.0)
    miss[0, [0, 2]] = 0.0  # every motion starts with its pelvis above the origin (the features' frame)
    shift = spread(miss, traj_mask, sigma)
    if held is not None and np.any(held):
        anchors = traj_mask | np.asarray(held, bool)  # a held frame without a trajectory point: no vertical miss
        shift[:, 1] = spread(miss[:, 1], anchors, sigma)
    return (np.asarray(joints, np.float64) + shift[:, None]).astype(np.float32)


def pelvis_keyframes(pose_mask: np.ndarray | None, joint_mask: np.ndarray | None) -> np.ndarray | None:
    """``[T]`` the keyframes whose pose includes the pelvis (the frames :func:`pin_pelvis` holds)."""
    if pose_mask is None:
        return None
    keys = np.asarray(pose_mask, bool)
    return keys if joint_mask is None else keys & np.asarray(joint_mask, bool)[:, 0]


def interpolate_turn(values: np.ndarray, marked: np.ndarray, sigma: float = PIN_SIGMA_FRAMES) -> np.ndarray:
    """``[T]`` ``values`` given on the ``marked [T]`` frames, linear between consecutive marked
    frames (two facing targets 20 frames apart both want the body turned: no fading between
    them) and fading out by a Gaussian of the distance beyond the first and the last."""
    frames = np.flatnonzero(marked)
    t = np.arange(len(values), dtype=np.float64)
    out = np.interp(t, frames, values[frames])
    before, after = t < frames[0], t > frames[-1]
    out[before] *= np.exp(-((frames[0] - t[before]) ** 2) / (2 * sigma**2))
    out[after] *= np.exp(-((t[after] - frames[-1]) ** 2) / (2 * sigma**2))
    return out


def face_headings(joints: np.ndarray, facing: np.ndarray, facing_mask: np.ndarray, skeleton: Skeleton,
                  keyframes: np.ndarray | None = None) -> np.ndarray:
    """``[T, J, 3]`` the motion turned about each frame's pelvis (the vertical through it) so
    the body faces ``facing [T]`` (radians; 0 faces +Z, HumanML3D's hips-and-shoulders facing)
    on the ``facing_mask [T]`` frames, the turn linear between them and fading out beyond
    (:func:`interpolate_turn`, on the heading error unwrapped along the frames); ``keyframes [T]`` frames
    (not facing frames themselves) are not turned, so a keyframe pose stays met. The pelvis
    stays where it is."""
    from ikmo.agents.geometry import facing_yaw, rot_y

    mask = np.asarray(facing_mask, bool)
    out = np.asarray(joints, np.float64).copy()
    if not mask.any():
        return out.astype(np.float32)
    miss = np.zeros((len(out), 1))
    frames = np.flatnonzero(mask)
    for t in frames:
        miss[t, 0] = math.remainder(float(facing[t]) - facing_yaw(out[t], skeleton), 2 * math.pi)
    # Unwrapped in frame order: facing back (±180°), neighbouring misses of +179° and −179° are
    # the same turn, not two that cancel between them.
    miss[frames, 0] = np.unwrap(miss[frames, 0])
    held = mask if keyframes is None else mask | np.asarray(keyframes, bool)  # keyframes keep their pose: no turn
    turn = interpolate_turn(miss[:, 0], held)
    for t in np.flatnonzero(np.abs(turn) > 1e-9):
        out[t] = (out[t] - out[t, 0]) @ rot_y(turn[t]).T + out[t, 0]
    return out.astype(np.float32)


def features_for_joints(joints: np.ndarray, features: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """``[T, D]`` features that recover to ``joints [T, J, 3]`` (whose pelvis starts above the
    origin), keeping the heading of ``features [T, D]`` (the sampler's root rotation)."""
    joints = np.asarray(joints, np.float32)
    frames = joints.shape[0]
    sl = skeleton.slices
    heading, _ = kinematics.root_rotation_and_position(torch.from_numpy(np.asarray(features, np.float32)))

    def turned(q: torch.Tensor, v: np.ndarray) -> np.ndarray:
        """``v [T, K, 3]`` rotated into the facing frame of ``q [T, 4]``."""
        return kinematics.qrot(q[:, None].expand(*v.shape[:2], 4), torch.from_numpy(np.ascontiguousarray(v))).numpy()

    root = joints[:, 0]
    # Row t stores the pelvis step t → t+1 in the facing frame of t+1 (HumanML3D's layout; the
    # last row, which recovery never reads, repeats the step before it).
    step = np.concatenate([root[1:] - root[:-1], root[-1:] - root[-2:-1]])
    facing = torch.cat([heading[1:], heading[-1:]])
    linear = turned(facing, step[:, None])[:, 0]
    ground = root.copy()
    ground[:, 1] = 0.0
    local = turned(heading, joints[:, 1:] - ground[:, None])
    moves = np.concatenate([joints[1:] - joints[:-1], joints[-1:] - joints[-2:-1]])  # the last frame's is extrapolated
    velocity = turned(heading, moves)
    # Rotations and contacts do not depend on where the motion stands or faces, so HumanML3D's
    # processing (which re-centres, floors and turns it) gives them; one extrapolated frame
    # makes its T-1 rows T.
    extended = np.concatenate([joints, 2 * joints[-1:] - joints[-2:-1]])
    target = None if skeleton.target_offsets is not None else rest_offsets(skeleton, joints)  # rigid already: its own
    processed = kinematics.features_from_joints(extended, skeleton=skeleton, target_offsets=target)
    out = np.array(features, np.float32, copy=True)
    out[:, sl.root_lin_vel] = linear[:, [0, 2]]
    out[:, sl.root_height] = root[:, 1:2]
    out[:, sl.ric] = local.reshape(frames, -1)
    out[:, sl.rot] = processed[:, sl.rot]
    out[:, sl.local_vel] = velocity.reshape(frames, -1)
    out[:, sl.contacts] = processed[:, sl.contacts]
    return out


def path_targets(
    joints: np.ndarray,
    features: np.ndarray,
    world_path: np.ndarray | None,
    world_path_mask: np.ndarray | None,
    body_path: np.ndarray | None,
    body_path_mask: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(targets [T, J, 3], mask [T, J])`` every joint-path target in the world: body-frame
    ones placed by the motion's pelvis and the sampler's heading (the finished features keep
    it); a world target wins where both frames set the same joint and frame."""
    targets = np.zeros(joints.shape, np.float64)
    mask = np.zeros(joints.shape[:2], bool)
    if body_path is not None and body_path_mask is not None:
        heading, _ = kinematics.root_rotation_and_position(torch.from_numpy(np.asarray(features, np.float32)))
        world = body_to_world(np.asarray(body_path, np.float64), joints[:, 0].astype(np.float64), heading.numpy().astype(np.float64))
        m = np.asarray(body_path_mask, bool)
        targets[m], mask = world[m], mask | m
    if world_path is not None and world_path_mask is not None:
        m = np.asarray(world_path_mask, bool)
        targets[m], mask = np.asarray(world_path, np.float64)[m], mask | m
    return targets, mask


def held_entries(shape: tuple[int, int], traj_mask: np.ndarray | None, pose_mask: np.ndarray | None,
                 joint_mask: np.ndarray | None, *path_masks: np.ndarray | None) -> np.ndarray:
    """``[T, J]`` the joint positions a control fixes: the pelvis on trajectory frames, a
    keyframe's joints (those of ``joint_mask``, all where it is None), joint-path targets."""
    held = np.zeros(shape, bool)
    if traj_mask is not None:
        held[:, 0] |= np.asarray(traj_mask, bool)
    if pose_mask is not None:
        keyframes = np.asarray(pose_mask, bool)
        held |= keyframes[:, None] & (True if joint_mask is None else np.asarray(joint_mask, bool))
    for mask in path_masks:
        if mask is not None:
            held |= np.asarray(mask, bool)
    return held


#: A foot whose toe is below this height (m) is near the ground: the jitter removal leaves it
#: where the sampler put it (twice the skating metric's 5 cm).
NEAR_GROUND_M = 0.10


def grounded_feet(joints: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """``[T, J]`` the ankles and toes of a foot that is on or near the ground (a contact label
    above 0.5, or the toe under :data:`NEAR_GROUND_M`): held by the jitter removal, which then
    smooths the swing only. Smoothing the plants too rounded each touchdown into a slow slide:
    on 16 test motions (λ = 1) the skating ratio went from 0.134 to 0.181, holding only the
    labelled contacts to 0.167, with this rule to 0.136."""
    held = np.zeros(joints.shape[:2], bool)
    for side, (_, _, ankle, toe) in LEGS.items():
        near = (contacts[:, list(CONTACT_COLUMNS[side])] > 0.5).any(axis=-1) | (joints[:, toe, 1] < NEAR_GROUND_M)
        held[:, ankle] |= near
        held[:, toe] |= near
    return held


def finish_motion(
    features: np.ndarray,
    skeleton: Skeleton,
    *,
    traj: np.ndarray | None = None,
    traj_mask: np.ndarray | None = None,
    poses: np.ndarray | None = None,
    pose_mask: np.ndarray | None = None,
    joint_mask: np.ndarray | None = None,
    world_path: np.ndarray | None = None,
    world_path_mask: np.ndarray | None = None,
    body_path: np.ndarray | None = None,
    body_path_mask: np.ndarray | None = None,
    facing: np.ndarray | None = None,
    facing_mask: np.ndarray | None = None,
    options: FinishOptions | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(features [T, D], joints [T, J, 3])`` of the finished motion from the sampler's
    de-normalised ``features [T, D]``, for the trajectory points ``traj [T, 3]`` at
    ``traj_mask [T]`` and the keyframe ``poses [T, J, 3]`` at ``pose_mask [T]`` (their joints
    in ``joint_mask [T, J]``: a joint left out does not shape the skeleton). Frames where a leg
    joint has a joint-path target (``world_path``/``body_path`` with their masks ``[T, J]``)
    are left to Motion Optimization by the foot clean-up, as keyframes are. ``facing [T]`` at
    ``facing_mask [T]``: the body's heading (radians, 0 faces +Z) on those frames."""
    opts = options or FinishOptions()
    features = np.asarray(features, np.float32)
    if features.ndim != 2 or features.shape[1] != skeleton.feature_dim or features.shape[0] < 2:
        raise ValueError(f"features: expected [T >= 2, {skeleton.feature_dim}], got {list(features.shape)}")
    keyframes = None if pose_mask is None else np.asarray(pose_mask, bool)
    shapes = seen = None
    if poses is not None and keyframes is not None:
        shapes = np.asarray(poses)[keyframes]
        seen = None if joint_mask is None else np.asarray(joint_mask, bool)[keyframes]
    joints = kinematics.recover_joints(features, skeleton=skeleton)
    if opts.smoothing > 0 and skeleton.name == "humanml3d":
        fixed = held_entries(joints.shape[:2], traj_mask, keyframes, joint_mask, world_path_mask, body_path_mask)
        fixed |= grounded_feet(joints, features[:, skeleton.slices.contacts])
        joints = smooth_held(joints, fixed, opts.smoothing)
    joints = rigid_joints(joints, skeleton, shapes, seen)
    if keyframes is not None and keyframes.any() and poses is not None:
        joints = snap_keyframes(joints, skeleton, poses, keyframes, joint_mask, traj, traj_mask)
        joints = rigid_joints(joints, skeleton, shapes, seen)  # the bent chest and pelvis made rigid again
    if facing is not None and facing_mask is not None:
        joints = face_headings(joints, facing, facing_mask, skeleton, keyframes)
    held = pelvis_keyframes(keyframes, joint_mask)
    if traj is not None and traj_mask is not None:
        joints = pin_pelvis(joints, traj, traj_mask, held=held)
    targets, targeted = path_targets(joints, features, world_path, world_path_mask, body_path, body_path_mask)
    if targeted.any():
        free = None if traj_mask is None else ~np.asarray(traj_mask, bool)
        for _ in range(REACH_ROUNDS):  # a branch joint (a collar) bent alone is not rigid: fit, bend again
            joints = rigid_joints(reach_paths(joints, skeleton, targets, targeted, free), skeleton, shapes, seen)
            if np.linalg.norm(joints[targeted] - targets[targeted], axis=-1).max() < REACH_TOLERANCE_M:
                break
        if traj is not None and traj_mask is not None:
            joints = pin_pelvis(joints, traj, traj_mask, held=held)
    if opts.foot_cleanup and skeleton.name == "humanml3d":
        fixed = np.zeros(len(joints), bool) if keyframes is None else keyframes.copy()
        for mask in (world_path_mask, body_path_mask):
            if mask is not None:
                fixed |= np.asarray(mask, bool)[:, list(LEG_JOINTS)].any(axis=-1)
        joints = fix_foot_skating(joints, features[:, skeleton.slices.contacts], skeleton=skeleton, fixed=fixed,
                                  smoothing=LEG_SMOOTHING * opts.smoothing, knee_smoothing=opts.smoothing,
                                  floor=0.0 if opts.floor else None)
    return features_for_joints(joints, features, skeleton), joints


__all__ = ["LEG_JOINTS", "LEG_SMOOTHING", "FinishOptions", "face_headings", "features_for_joints", "finish_motion", "held_entries", "pin_pelvis", "rest_offsets", "rigid_joints", "snap_keyframes", "spread"]
