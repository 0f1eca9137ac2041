"""Joint-path targets reached in the finished motion, bone lengths kept.

Motion Optimization meets a joint-path target in the sampler's features, whose joint positions
are free: it moves the wrist and leaves the elbow, so the bone between them stretches. Finishing
fits a rigid skeleton to those joints, which pulls the wrist back off its target. This step bends
each targeted joint's limb onto its target after the rigid fit: a short chain above the joint
(up to three bones, never through the pelvis) is solved by FABRIK with its first joint held,
the joints below move with their chain, and the corrections fade out over the frames around
(:func:`ikmo.finish.spread`), as keyframes and pelvis corrections do.

A target out of the limb's reach (a wrist target given with no trajectory, where the sampled
body stands elsewhere) first moves the whole body towards it, on frames where the pelvis is
free (no trajectory point): the smallest translation that brings the target within the chain's
reach, faded out over the frames around like every other correction. Where a chain bends the
spine, the branches leaving it (the neck, the other collar) turn with it, so the rigid skeleton
fitted afterwards reproduces the bend instead of undoing it.
"""

from __future__ import annotations

import numpy as np

from ikmo.export.rig import swing
from ikmo.skeleton import Skeleton

#: Bones in a chain FABRIK bends (wrist: collar → shoulder → elbow → wrist).
CHAIN_BONES = 3
#: FABRIK sweeps per target; a reachable target is met to well under a millimetre.
SWEEPS = 30
#: A body shift leaves the target this far inside the chain's full reach (a straight limb).
REACH_SLACK = 0.95
#: Passes of the body shift (each moves by the mean of what a frame's targets still need, so
#: one target's need is halved per pass while the other is met; conflicting ones settle between).
SHIFT_PASSES = 8


def chain_to(joint: int, parents: np.ndarray, bones: int = CHAIN_BONES) -> list[int]:
    """The joints from the chain's held first joint down to ``joint``: up to ``bones`` bones
    above it, stopping below the pelvis (a limb does not swing the pelvis)."""
    chain = [joint]
    while len(chain) <= bones and parents[chain[-1]] > 0:
        chain.append(int(parents[chain[-1]]))
    return chain[::-1]


def fabrik(points: np.ndarray, target: np.ndarray, sweeps: int = SWEEPS) -> np.ndarray:
    """``points [N, 3]`` of a chain (first held) bent so its last point reaches ``target`` (or
    points straight at it, where it is out of reach), every segment keeping its length."""
    p = np.array(points, np.float64, copy=True)
    lengths = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    base = p[0].copy()
    if np.linalg.norm(target - base) >= lengths.sum():
        direction = (target - base) / max(np.linalg.norm(target - base), 1e-12)
        return base + np.concatenate([[0.0], np.cumsum(lengths)])[:, None] * direction
    for _ in range(sweeps):
        p[-1] = target
        for i in range(len(p) - 2, -1, -1):
            d = p[i] - p[i + 1]
            p[i] = p[i + 1] + d / max(np.linalg.norm(d), 1e-12) * lengths[i]
        p[0] = base
        for i in range(1, len(p)):
            d = p[i] - p[i - 1]
            p[i] = p[i - 1] + d / max(np.linalg.norm(d), 1e-12) * lengths[i - 1]
        if np.linalg.norm(p[-1] - target) < 1e-5:
            break
    return p


def descendants(joint: int, parents: np.ndarray) -> list[int]:
    """Every joint below ``joint`` (the tables list parents before children)."""
    below = {joint}
    for j in range(len(parents)):
        if parents[j] in below:
            below.add(j)
    return sorted(below - {joint})


def body_to_world(body: np.ndarray, pelvis: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Body-frame targets ``[T, J, 3]`` (x left, y up from the pelvis, z forward) placed in the
    world by the pelvis ``[T, 3]`` and the root's heading quaternions ``[T, 4]`` (HumanML3D's
    ``r_rot``: a body-frame offset ``v`` is ``qrot(qinv(r_rot), v)`` in the world)."""
    w, y = heading[:, 0], heading[:, 2]
    angle = 2 * np.arctan2(y, w)  # the y-rotation r_rot stands for
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    x, z = body[..., 0], body[..., 2]
    world_x, world_z = x * c - z * s, x * s + z * c  # qinv(r_rot) turns by -angle about y
    return np.stack([world_x + pelvis[:, None, 0], body[..., 1] + pelvis[:, None, 1], world_z + pelvis[:, None, 2]], axis=-1)


def body_shift(joints: np.ndarray, parents: np.ndarray, targets: np.ndarray, mask: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``[T, 3]`` per frame, the translation of the whole body that brings every target of
    ``mask [T, J]`` within its chain's reach (no further than :data:`REACH_SLACK` of the
    straight chain, no nearer than the chain folds; horizontally first,
    :func:`horizontal_first`; the mean of what each target needs), on the ``free [T]`` frames;
    zero elsewhere, before spreading."""
    shift = np.zeros((len(joints), 3))
    for t in np.flatnonzero(mask.any(axis=1) & free):
        needs = []
        for joint in np.flatnonzero(mask[t]):
            chain = chain_to(int(joint), parents)  # a hip or spine1 alone: no bone, only the shift moves it
            bones = np.linalg.norm(np.diff(joints[t, chain], axis=0), axis=-1)
            # The nearest a chain folds to: a thigh alone (hip → knee) is always its length away.
            nearest = max(0.0, 2 * bones.max(initial=0.0) - bones.sum())
            reach = max(REACH_SLACK * bones.sum(), nearest)
            gap = targets[t, joint] - joints[t, chain[0]]
            dist = max(float(np.linalg.norm(gap)), 1e-9)
            if dist < nearest:  # too near for a chain that cannot fold that far: step away
                needs.append(gap * (1 - nearest / dist))
            else:
                needs.append(horizontal_first(gap, reach))
        if needs:
            shift[t] = np.mean(needs, axis=0)
    return shift


def horizontal_first(gap: np.ndarray, reach: float) -> np.ndarray:
    """The smallest move of a chain's base that brings a target ``gap`` away within ``reach``,
    moving up or down only by what the chain cannot cover vertically: a foot target far ahead on
    the floor moves the body forward, not into the floor."""
    dy = float(gap[1])
    vertical = dy - float(np.clip(dy, -reach, reach))
    across = np.sqrt(max(reach**2 - (dy - vertical) ** 2, 0.0))
    flat = np.array([gap[0], 0.0, gap[2]])
    h = float(np.linalg.norm(flat))
    out = flat * (1 - across / h) if h > across else np.zeros(3)
    out[1] = vertical
    return out


def reach_paths(joints: np.ndarray, skeleton: Skeleton, targets: np.ndarray, mask: np.ndarray,
                pelvis_free: np.ndarray | None = None) -> np.ndarray:
    """``[T, J, 3]`` the motion with each joint of ``mask [T, J]`` at its world target
    ``targets [T, J, 3]`` on its frames and the frames around following. Targets out of their
    limb's reach first move the body (:func:`body_shift`) on the ``pelvis_free [T]`` frames
    (default: every frame). Targets are then solved from the pelvis outwards, so a joint's
    target is met after the targets above it moved it."""
    from ikmo.finish import spread

    out = np.array(joints, np.float64, copy=True)
    mask = np.asarray(mask, bool)
    if not mask.any():
        return out.astype(np.float32)
    parents = np.asarray(skeleton.parents)
    free = np.ones(len(out), bool) if pelvis_free is None else np.asarray(pelvis_free, bool)
    for _ in range(SHIFT_PASSES):
        shift = body_shift(out, parents, targets, mask, free)
        if not np.abs(shift).max() > 0:
            break
        out += spread(shift, mask.any(axis=1) | ~free)[:, None]
    depth = np.array([len(chain_to(j, parents, bones=len(parents))) for j in range(len(parents))])
    for joint in sorted(np.flatnonzero(mask.any(axis=0)), key=lambda j: depth[j]):
        chain = chain_to(int(joint), parents)
        frames = np.flatnonzero(mask[:, joint])
        delta = np.zeros_like(out)
        for t in frames:
            bent = fabrik(out[t, chain], np.asarray(targets[t, joint], np.float64))
            delta[t] = bent_pose(out[t], parents, chain, bent) - out[t]
        marked = np.zeros(len(out), bool)
        marked[frames] = True
        out += spread(delta, marked)
    return out.astype(np.float32)


def bent_pose(pose: np.ndarray, parents: np.ndarray, chain: list[int], bent: np.ndarray) -> np.ndarray:
    """``[J, 3]`` ``pose`` with ``chain`` moved to ``bent``: the joints below the chain's last
    joint ride with it, and every other branch leaving a chain joint (the neck and the other
    collar leaving spine3) turns with the chain's bone out of that joint, so the posed body stays
    one a rigid skeleton can reproduce."""
    out = pose.copy()
    out[chain] = bent
    in_chain = set(chain)
    for k, c in enumerate(chain):
        for child in np.flatnonzero(parents == c):
            if int(child) in in_chain:
                continue
            subtree = [int(child), *descendants(int(child), parents)]
            if k + 1 < len(chain):
                rot = swing(pose[chain[k + 1]] - pose[c], bent[k + 1] - bent[k])
                out[subtree] = bent[k] + (pose[subtree] - pose[c]) @ rot.T
            else:  # below the targeted joint: carried along
                out[subtree] = pose[subtree] + (bent[k] - pose[c])
    return out
