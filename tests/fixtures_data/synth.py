"""Synthetic motion files for the data tests: a walking 22-joint body written as BVH (any
units, up axis and channel order) or as ASF/AMC, with an independent scipy forward
kinematics as the expected answer, and small HumanML3D-style folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

# SMPL-like names (ikmo's "smpl-22" map) in HumanML3D order, and a rest pose in metres (Y up,
# facing +Z, left is +X).
NAMES = (
    "Hips", "LeftUpLeg", "RightUpLeg", "Spine", "LeftLeg", "RightLeg", "Spine1", "LeftFoot", "RightFoot",
    "Spine2", "LeftToe", "RightToe", "Neck", "LeftShoulder", "RightShoulder", "Head", "LeftArm", "RightArm",
    "LeftForeArm", "RightForeArm", "LeftHand", "RightHand",
)  # fmt: skip
PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
REST = np.array(
    [
        [0, 0, 0], [0.09, -0.08, 0], [-0.09, -0.08, 0], [0, 0.12, -0.01], [0.01, -0.40, 0], [-0.01, -0.40, 0],
        [0, 0.14, 0], [0, -0.42, -0.02], [0, -0.42, -0.02], [0, 0.06, 0.01], [0, -0.06, 0.13], [0, -0.06, 0.13],
        [0, 0.21, -0.02], [0.07, 0.12, 0], [-0.07, 0.12, 0], [0, 0.10, 0.02], [0.12, -0.02, 0], [-0.12, -0.02, 0],
        [0.26, 0, 0], [-0.26, 0, 0], [0.25, 0, 0], [-0.25, 0, 0],
    ],
    dtype=np.float64,
)  # fmt: skip
PELVIS_HEIGHT = 0.93

# Y-up → other up axes (proper rotations), applied to positions when writing a file.
TO_UP = {
    "y": np.eye(3),
    "z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "-z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "x": np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]),
}


def walk(seconds: float, fps: float, seed: int = 0, turn_deg_per_s: float = 10.0) -> tuple[np.ndarray, Rotation]:
    """A walk: root positions ``[T, 3]`` (metres, Y up) and local rotations (``T*22``, row-major)."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * fps) + 1) / fps
    phase = 2 * np.pi * 0.9 * t
    n = len(t)
    rotvec = np.zeros((n, 22, 3))
    yaw = np.radians(turn_deg_per_s) * t
    rotvec[:, 0, 1] = yaw
    rotvec[:, 0, 0] = 0.05 * np.sin(2 * phase)
    for side, sign in ((1, 1.0), (2, -1.0)):
        rotvec[:, side, 0] = -0.45 * sign * np.sin(phase)  # hip flexion
        rotvec[:, side + 3, 0] = 0.5 * (1 + sign * np.sin(phase + 0.6))  # knee (bends backwards: +x)
    for side, sign in ((16, 1.0), (17, -1.0)):
        rotvec[:, side, 2] = -sign * 1.2  # arms down from the T-pose
        rotvec[:, side, 0] = 0.35 * sign * np.sin(phase)
        rotvec[:, side + 2, 1] = sign * (0.3 + 0.1 * np.sin(phase))
    rotvec += rng.normal(scale=0.02, size=rotvec.shape)
    speed = 1.2
    heading = np.stack([np.sin(yaw), np.zeros(n), np.cos(yaw)], axis=-1)
    root = np.cumsum(heading * speed / fps, axis=0)
    root[:, 1] = PELVIS_HEIGHT + 0.02 * np.sin(2 * phase)
    return root, Rotation.from_rotvec(rotvec.reshape(-1, 3))


def fk(root: np.ndarray, local: Rotation, offsets: np.ndarray = REST, parents: tuple[int, ...] = PARENTS) -> np.ndarray:
    """Reference forward kinematics with scipy: global positions ``[T, J, 3]``."""
    n, j = len(root), len(parents)
    rots = [Rotation.from_quat(local.as_quat().reshape(n, j, 4)[:, k]) for k in range(j)]
    glob: list[Rotation] = [rots[0]]
    pos = np.zeros((n, j, 3))
    pos[:, 0] = root
    for k in range(1, j):
        p = parents[k]
        pos[:, k] = pos[:, p] + glob[p].apply(offsets[k])
        glob.append(glob[p] * rots[k])
    return pos


def resample_reference(root: np.ndarray, local: Rotation, fps_in: float, fps_out: float) -> tuple[np.ndarray, Rotation]:
    """scipy ``Slerp`` of every joint's rotation and linear root, at ``fps_out`` (independent of ikmo)."""
    n = len(root)
    j = len(local) // n
    t_in = np.arange(n) / fps_in
    n_out = int(np.floor((n - 1) * fps_out / fps_in + 1e-6)) + 1
    t_out = np.minimum(np.arange(n_out) / fps_out, t_in[-1])
    quats = local.as_quat().reshape(n, j, 4)
    out = np.zeros((n_out, j, 4))
    for k in range(j):
        out[:, k] = Slerp(t_in, Rotation.from_quat(quats[:, k]))(t_out).as_quat()
    new_root = np.stack([np.interp(t_out, t_in, root[:, a]) for a in range(3)], axis=-1)
    return new_root, Rotation.from_quat(out.reshape(-1, 4))


def bvh_text(
    root: np.ndarray,
    local: Rotation,
    fps: float,
    *,
    names: tuple[str, ...] = NAMES,
    offsets: np.ndarray = REST,
    parents: tuple[int, ...] = PARENTS,
    scale: float = 1.0,
    up: str = "y",
    orders: list[str] | None = None,
    position_channels: tuple[int, ...] = (),
    end_sites: bool = True,
) -> str:
    """A BVH file of the motion: ``scale`` file units per metre, ``up`` axis, per-joint Euler
    ``orders`` (default ZXY), position channels also on the listed non-root joints."""
    n, j = len(root), len(parents)
    orders = orders or ["ZXY"] * j
    r_up = TO_UP[up]
    rot_up = Rotation.from_matrix(r_up)
    quats = local.as_quat().reshape(n, j, 4)
    children: dict[int, list[int]] = {}
    for k, p in enumerate(parents):
        children.setdefault(p, []).append(k)
    lines = ["HIERARCHY"]
    channel_cols: list[np.ndarray] = []
    root_pos = (root @ r_up.T) * scale
    file_offsets = offsets * scale

    def chans(k: int) -> list[str]:
        rot = [f"{a}rotation" for a in orders[k]]
        if k == 0 or k in position_channels:
            return ["Xposition", "Yposition", "Zposition", *rot]
        return rot

    def emit(k: int, depth: int) -> None:
        ind = "  " * depth
        off = file_offsets[k] @ r_up.T if k != 0 else np.zeros(3)
        lines.append(f"{ind}{'ROOT' if k == 0 else 'JOINT'} {names[k]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        c = chans(k)
        lines.append(f"{ind}  CHANNELS {len(c)} {' '.join(c)}")
        # Turning the whole body into another up axis conjugates every local rotation.
        rq = rot_up * Rotation.from_quat(quats[:, k]) * rot_up.inv()
        euler = rq.as_euler(orders[k], degrees=True)
        cols = []
        if k == 0:
            cols.append(root_pos)
        elif k in position_channels:
            cols.append(np.broadcast_to(off, (n, 3)))
        cols.append(euler)
        channel_cols.append(np.concatenate(cols, axis=1))
        kids = children.get(k, [])
        for kid in kids:
            emit(kid, depth + 1)
        if not kids and end_sites:
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET 0.000000 {0.05 * scale:.6f} 0.000000")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit(0, 0)
    values = np.concatenate(channel_cols, axis=1)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / fps:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


# --- ASF/AMC ---------------------------------------------------------------------------------

ASF_TEXT = """# synthetic
:version 1.10
:name TEST
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lhipjoint
     direction 0.6 -0.8 0
     length 1.5
     axis 0 0 0 XYZ
  end
  begin
     id 2
     name lfemur
     direction 0 -1 0
     length 7.0
     axis 0 0 20 XYZ
    dof rx ry rz
  end
  begin
     id 3
     name ltibia
     direction 0 -1 0
     length 7.2
     axis 0 0 20 XYZ
    dof rx
  end
:hierarchy
  begin
    root lhipjoint
    lhipjoint lfemur
    lfemur ltibia
  end
"""


def amc_text(frames: int, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    out = [":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(1, frames + 1):
        out.append(str(f))
        out.append("root " + " ".join(f"{v:.4f}" for v in rng.normal(size=6) * [5, 5, 5, 20, 20, 20]))
        out.append("lfemur " + " ".join(f"{v:.4f}" for v in rng.normal(size=3) * 30))
        out.append(f"ltibia {rng.normal() * 30:.4f}")
    return "\n".join(out) + "\n"


# --- HumanML3D-style folders -----------------------------------------------------------------


def humanml_folder(
    root: Path,
    motions: dict[str, np.ndarray],
    texts: dict[str, str],
    splits: dict[str, list[str]],
    mean: np.ndarray,
    std: np.ndarray,
) -> Path:
    (root / "new_joint_vecs").mkdir(parents=True, exist_ok=True)
    (root / "texts").mkdir(parents=True, exist_ok=True)
    for name, m in motions.items():
        np.save(root / "new_joint_vecs" / f"{name}.npy", m)
    for name, t in texts.items():
        (root / "texts" / f"{name}.txt").write_text(t, encoding="utf-8")
    for split, ids in splits.items():
        (root / f"{split}.txt").write_text("".join(i + "\n" for i in ids), encoding="utf-8")
    np.save(root / "Mean.npy", mean.astype(np.float32))
    np.save(root / "Std.npy", std.astype(np.float32))
    return root
