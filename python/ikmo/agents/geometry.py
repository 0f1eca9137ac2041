"""Small geometry shared by the agents: yaw rotations, facing, uprighting and direction FK.

Conventions (HumanML3D world frame): metres, Y up, a body at rest faces +Z and its left is +X.
A *heading* or *yaw* ``ψ`` (radians) is a rotation about +Y; ``ψ = 0`` faces +Z and a positive
``ψ`` turns toward +X, i.e. to the body's left: ``direction(ψ) = (sin ψ, 0, cos ψ)``.

Poses are ``[22, 3]`` global joint positions. Whatever produced them (an image estimator, an
SMPL model, a hand-written file), :func:`assemble_from_directions` rebuilds them bone by bone
from the HumanML3D target skeleton's bone lengths, so every keyframe has the body the model
was trained on.
"""

from __future__ import annotations

import numpy as np

from ikmo.errors import NonFiniteError, ShapeError
from ikmo.skeleton import HUMANML3D, Skeleton

# Unit directions of the bones whose direction an image does not show (pelvis→hips, the
# spine, collars, neck→head), in the trunk frame (X = body left from the hip or shoulder
# line, Y = up along pelvis→mid-shoulders, Z = forward). Medians over the frames of the real
# HumanML3D motion 012314, left/right symmetrised; `tests/test_agents_keyframes.py` checks
# them against that motion when the shared reference folder is present.
RIGID_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "left_hip": (0.566, -0.791, 0.229),
    "right_hip": (-0.566, -0.791, 0.229),
    "spine1": (0.0, 0.842, -0.540),
    "spine2": (0.0, 0.985, 0.174),
    "spine3": (0.0, 0.776, 0.631),
    "neck": (0.0, 0.999, -0.039),
    "left_collar": (0.511, 0.847, -0.144),
    "right_collar": (-0.511, 0.847, -0.144),
    "left_shoulder": (0.974, -0.003, 0.222),
    "right_shoulder": (-0.974, -0.003, 0.222),
    "head": (0.0, 0.873, 0.488),
}

# Joint centres sit inside the body: how high above the floor each joint is when it is the
# one touching it (foot joints are the lowest in HumanML3D, ankles ~5 cm above them when
# the sole is flat, knees when kneeling, the pelvis when sitting on the floor).
FLOOR_CLEARANCE: dict[str, float] = {
    "left_foot": 0.0,
    "right_foot": 0.0,
    "left_ankle": 0.05,
    "right_ankle": 0.05,
    "left_knee": 0.06,
    "right_knee": 0.06,
    "pelvis": 0.10,
    "left_wrist": 0.03,
    "right_wrist": 0.03,
}
DEFAULT_CLEARANCE = 0.08


def normalize(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Unit vector(s) along the last axis; zero vectors stay zero."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def rot_y(yaw: float) -> np.ndarray:
    """3×3 rotation about +Y by ``yaw`` radians (turns +Z toward +X)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def heading_direction(yaw: float) -> np.ndarray:
    """Unit horizontal direction of a heading."""
    return np.array([np.sin(yaw), 0.0, np.cos(yaw)])


def yaw_of(direction: np.ndarray) -> float:
    """Heading of a (horizontal part of a) direction vector."""
    return float(np.arctan2(direction[0], direction[2]))


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3×3) that turns direction ``a`` onto direction ``b``."""
    a, b = normalize(a), normalize(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: rotate 180° about any axis perpendicular to a
        axis = normalize(np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 0.0, 1.0]))
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def frame_from(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Right-handed body frame (columns X=left, Y=up, Z=forward) from a left-pointing and an up vector."""
    x = normalize(lateral)
    y = normalize(up - np.dot(up, x) * x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def check_pose(pose: object, name: str = "pose", skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """A ``[J, 3]`` float array of finite numbers, or a :class:`ShapeError`/:class:`NonFiniteError` naming ``name``."""
    try:
        arr = np.asarray(pose, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"{name}: expected a {skeleton.n_joints}×3 array of numbers ({e})") from None
    if arr.shape != (skeleton.n_joints, 3):
        raise ShapeError(f"{name}: expected shape ({skeleton.n_joints}, 3) (joints × xyz), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = sorted({skeleton.joint_names[j] for j in np.argwhere(~np.isfinite(arr))[:, 0]})
        raise NonFiniteError(f"{name}: NaN or infinity in joint(s) {', '.join(bad)}")
    return arr


def facing_yaw(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> float:
    """The heading a pose faces, from its hips and shoulders (HumanML3D's ``face_joints``)."""
    r_hip, l_hip, r_sh, l_sh = skeleton.face_joints
    across = (pose[r_hip] - pose[l_hip]) + (pose[r_sh] - pose[l_sh])  # points to the body's right
    forward = np.cross([0.0, 1.0, 0.0], across)
    if np.linalg.norm(forward[[0, 2]]) < 1e-6:
        return 0.0
    return yaw_of(forward)


def rotate_about_pelvis(pose: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Rotate a pose about its pelvis (joint 0)."""
    root = pose[0]
    return (pose - root) @ rotation.T + root


def set_facing(pose: np.ndarray, yaw: float, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Turn a pose about the vertical through its pelvis so it faces ``yaw``."""
    return rotate_about_pelvis(pose, rot_y(yaw - facing_yaw(pose, skeleton)))


def mirror_pose(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """The mirror image through the body's sagittal plane X=0: negate X and swap left/right joints."""
    out = np.asarray(pose, dtype=np.float64)[list(skeleton.mirror_map)].copy()
    out[:, 0] *= -1
    return out


def bone_lengths(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Length of each joint's bone to its parent (0 for the root)."""
    parents = np.array(skeleton.parents)
    out = np.zeros(len(parents))
    out[1:] = np.linalg.norm(pose[1:] - pose[parents[1:]], axis=-1)
    return out


def target_bone_lengths(skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """The target skeleton's bone lengths (metres for HumanML3D)."""
    if skeleton.target_offsets is None:
        raise ShapeError(f"{skeleton.name} has no target skeleton offsets")
    return np.linalg.norm(skeleton.target_offsets.astype(np.float64), axis=-1)


def assemble_from_directions(directions: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Forward kinematics from one unit direction per bone: joint = parent + length × direction.

    ``directions[j]`` is the direction from ``parent(j)`` to ``j`` (row 0 is ignored); the
    lengths are the target skeleton's, so the result has exactly its bone lengths.
    """
    lengths = target_bone_lengths(skeleton)
    dirs = normalize(np.asarray(directions, dtype=np.float64))
    pose = np.zeros((skeleton.n_joints, 3))
    for j, p in enumerate(skeleton.parents):  # parents always come before children
        if p >= 0:
            pose[j] = pose[p] + lengths[j] * dirs[j]
    return pose


def bone_directions(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Unit direction of each bone of a pose (row 0 zero)."""
    parents = np.array(skeleton.parents)
    out = np.zeros((skeleton.n_joints, 3))
    out[1:] = normalize(pose[1:] - pose[parents[1:]])
    return out


def rescale_to_skeleton(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Keep each bone's direction, give it the target skeleton's length (pelvis stays put)."""
    out = assemble_from_directions(bone_directions(pose, skeleton), skeleton)
    return out + pose[0]


def place_on_floor(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Shift a pose vertically so the joint nearest the floor sits at its clearance above y = 0."""
    clear = np.array([FLOOR_CLEARANCE.get(n, DEFAULT_CLEARANCE) for n in skeleton.joint_names])
    floor = float(np.min(pose[:, 1] - clear))
    out = pose.copy()
    out[:, 1] -= floor
    return out


# Rough segment masses (share of body mass) for the centre of mass of a pose: head, trunk,
# upper arms, forearms with hands, thighs, shanks with feet (de Leva's tables, rounded).
def centre_of_mass(pose: np.ndarray, skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """Approximate centre of mass of a HumanML3D-shaped pose."""
    i = {n: k for k, n in enumerate(skeleton.joint_names)}

    def mid(a: str, b: str) -> np.ndarray:
        return (pose[i[a]] + pose[i[b]]) / 2

    parts = [
        (0.08, pose[i["head"]]),
        (0.50, mid("pelvis", "spine3")),
        (0.027, mid("left_shoulder", "left_elbow")),
        (0.027, mid("right_shoulder", "right_elbow")),
        (0.022, mid("left_elbow", "left_wrist")),
        (0.022, mid("right_elbow", "right_wrist")),
        (0.10, mid("left_hip", "left_knee")),
        (0.10, mid("right_hip", "right_knee")),
        (0.061, mid("left_knee", "left_ankle")),
        (0.061, mid("right_knee", "right_ankle")),
    ]
    w = np.array([p[0] for p in parts])
    x = np.stack([p[1] for p in parts])
    return (w[:, None] * x).sum(0) / w.sum()


def neutral_pose(skeleton: Skeleton = HUMANML3D) -> np.ndarray:
    """A relaxed standing pose (arms down, legs straight) on the floor, facing +Z, pelvis over the origin."""
    dirs = np.zeros((skeleton.n_joints, 3))
    for j, name in enumerate(skeleton.joint_names):
        if name in RIGID_DIRECTIONS:
            dirs[j] = RIGID_DIRECTIONS[name]
        elif name.endswith(("_knee", "_ankle")):
            dirs[j] = (0.0, -1.0, 0.0)
        elif name.endswith("_foot"):
            dirs[j] = (0.0, -0.34, 0.94)
        elif name.endswith(("_elbow", "_wrist")):
            side = 1.0 if name.startswith("left") else -1.0
            dirs[j] = (0.08 * side, -1.0, 0.02)
    pose = place_on_floor(assemble_from_directions(dirs, skeleton), skeleton)
    pose[:, [0, 2]] -= pose[0, [0, 2]]
    return pose


def standing_pelvis_height(skeleton: Skeleton = HUMANML3D) -> float:
    """Pelvis height of the skeleton standing relaxed: the default trajectory height."""
    return float(neutral_pose(skeleton)[0, 1])
