"""Joint-path targets reached in the finished motion, bone lengths kept.

Motion Optimization meets a joint-path target in the sampler's features, whose joint positions
are free: it moves the wrist and leaves the elbow, so the bone between them stretches. Finishing
fits a rigid skeleton to those joints, which pulls the wrist back off its target. This step bends
each targeted joint's limb onto its target after the rigid fit: a short chain above the joint
(up to three bones, never through the pelvis) is solved by FABRIK with its first joint held,
the joints below move with their chain, and the corrections fade out over the frames around
(:func:`ikmo.finish.spread`), as keyframes and pelvis corrections do.
"""

from __future__ import annotations

import numpy as np

from ikmo.skeleton import Skeleton

#: Bones in a chain FABRIK bends (wrist: collar → shoulder → elbow → wrist).
CHAIN_BONES = 3
#: FABRIK sweeps per target; a reachable target is met to well under a millimetre.
SWEEPS = 30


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


def reach_paths(joints: np.ndarray, skeleton: Skeleton, targets: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``[T, J, 3]`` the motion with each joint of ``mask [T, J]`` at its world target
    ``targets [T, J, 3]`` on its frames and the frames around following. Targets are solved
    from the pelvis outwards, so a joint's target is met after the targets above it moved it."""
    from ikmo.finish import spread

    out = np.array(joints, np.float64, copy=True)
    mask = np.asarray(mask, bool)
    if not mask.any():
        return out.astype(np.float32)
    parents = np.asarray(skeleton.parents)
    depth = np.array([len(chain_to(j, parents, bones=len(parents))) for j in range(len(parents))])
    for joint in sorted(np.flatnonzero(mask.any(axis=0)), key=lambda j: depth[j]):
        chain = chain_to(int(joint), parents)
        moved = chain[1:] + descendants(int(joint), parents)
        frames = np.flatnonzero(mask[:, joint])
        delta = np.zeros((len(out), len(moved), 3))
        for t in frames:
            bent = fabrik(out[t, chain], np.asarray(targets[t, joint], np.float64))
            shift = np.zeros((len(parents), 3))
            shift[chain] = bent - out[t, chain]
            for j in descendants(int(joint), parents):  # the joints below ride with their chain
                shift[j] = shift[joint]
            delta[t] = shift[moved]
        marked = np.zeros(len(out), bool)
        marked[frames] = True
        out[:, moved] += spread(delta, marked)
    return out.astype(np.float32)
