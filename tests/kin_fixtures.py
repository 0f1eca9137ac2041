"""Synthetic motions for kinematics tests: smooth random joint angles on the HumanML3D
target skeleton, so bone lengths are exact and no reference folder is needed."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ikmo.skeleton import HUMANML3D, Skeleton, get_skeleton


def random_motion(
    rng: np.random.Generator, frames: int = 40, walk: float = 1.0, skeleton: Skeleton = HUMANML3D, offsets: np.ndarray | None = None
) -> np.ndarray:
    """A plausible-ish motion ``[T, J, 3]`` (the skeleton's units): smooth joint rotations, a
    wandering root. ``offsets`` (``[J, 3]``, default the skeleton's target offsets) are the bones."""
    skel = skeleton
    unit = float(skel.units_per_metre)
    offsets = (skel.target_offsets if offsets is None else offsets).astype(np.float64)
    t = np.linspace(0, 1, frames)
    # Smooth per-joint rotation vectors: a few random sinusoids.
    freqs = rng.uniform(0.5, 2.0, size=(skel.n_joints, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(skel.n_joints, 3))
    amps = rng.uniform(0.05, 0.5, size=(skel.n_joints, 3))
    rotvec = amps[None] * np.sin(2 * np.pi * freqs[None] * t[:, None, None] + phases[None])
    heading = rng.uniform(-np.pi, np.pi) + rng.uniform(-1.5, 1.5) * t
    rotvec[:, 0] = 0.0
    root_rot = Rotation.from_euler("y", heading[:, None])
    local = [Rotation.from_rotvec(rotvec[:, j]) for j in range(skel.n_joints)]
    world = [None] * skel.n_joints
    world[0] = root_rot
    joints = np.zeros((frames, skel.n_joints, 3))
    root_path = np.cumsum(rng.normal(0, 0.02 * walk, size=(frames, 3)), axis=0)
    root_path[:, 1] = 0.95 + 0.03 * np.sin(4 * np.pi * t)
    root_path[:, [0, 2]] += rng.uniform(-2, 2, size=2)
    joints[:, 0] = root_path * unit
    for child, parent in enumerate(skel.parents):
        if parent < 0:
            continue
        world[child] = world[parent] * local[child]
        joints[:, child] = joints[:, parent] + world[child].apply(offsets[child])
    return joints.astype(np.float32)


def kit_offsets() -> np.ndarray:
    """Bone offsets ``[21, 3]`` (mm) for the KIT-ML skeleton: its unit directions times rough
    adult bone lengths (KIT ships no target skeleton)."""
    kit = get_skeleton("kit")
    lengths = np.full(kit.n_joints, 250.0)
    for name, mm in (("pelvis", 100.0), ("head", 150.0), ("right_metatarsal", 80.0), ("left_metatarsal", 80.0),
                     ("right_toe", 60.0), ("left_toe", 60.0), ("right_knee", 420.0), ("left_knee", 420.0),
                     ("right_ankle", 400.0), ("left_ankle", 400.0)):
        lengths[kit.joint_names.index(name)] = mm
    directions = kit.raw_offsets / np.maximum(np.linalg.norm(kit.raw_offsets, axis=-1, keepdims=True), 1e-9)
    return directions * lengths[:, None]


def bone_variation(joints: np.ndarray) -> float:
    """The largest (max − min) / mean over frames of any HumanML3D bone's length: 0 for a rigid skeleton."""
    parents = np.asarray(HUMANML3D.parents)
    child = np.flatnonzero(parents >= 0)
    bones = np.linalg.norm(joints[:, child] - joints[:, parents[child]], axis=-1)
    return float(((bones.max(0) - bones.min(0)) / bones.mean(0)).max())
