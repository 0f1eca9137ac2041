"""Fit one fixed skeleton with per-joint rotations to a sequence of global joint positions.

HumanML3D stores global joint positions (and rotations that are *not* parent-relative), and a
generated motion does not keep its bone lengths exactly, so BVH, glTF and the Blender add-on all
need the same thing: one rest skeleton per file plus, on every frame, a rotation per joint whose
forward kinematics lands as close as possible to the given positions.

Choices (measured in ``tests/test_export_rig.py``):

* **Bone lengths**: the mean length of each bone over the motion (``lengths="mean"``), which
  minimises the average length mismatch; ``"first"`` takes frame 0 instead.
* **Rest pose**: the dataset's raw bone directions, except that the arm chains are laid out
  horizontally (a T-pose) because retargeting tools expect one; HumanML3D's raw table hangs the
  arms down.
* **Rotations**: a joint with one child gets the smallest rotation, relative to its parent's
  frame, that points the bone from the *reconstructed* joint at the *target* child, so length
  errors do not pile up along a chain; a joint with several children (pelvis, upper spine) gets
  the least-squares (Kabsch) rotation of its child offsets; a leaf keeps its parent's frame.

This module is pure numpy on purpose: the Blender add-on ships a copy of it (Blender's Python
has numpy but not ikmo or scipy), so it must not import anything else from ikmo.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_EPS = 1e-9


@dataclass(frozen=True)
class RigSkeleton:
    """The kinematic tree a rig is fitted on: names, parents (topologically sorted) and rest bone directions."""

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_directions: np.ndarray  # [J, 3] unit vectors (zero for the root), in the motion's axes

    @property
    def n_joints(self) -> int:
        return len(self.parents)

    def children(self, joint: int) -> list[int]:
        return [c for c, p in enumerate(self.parents) if p == joint]

    @classmethod
    def from_table(
        cls,
        joint_names: Sequence[str],
        parents: Sequence[int],
        raw_offsets: np.ndarray,
        chains: Sequence[Sequence[int]],
        tpose: bool = True,
    ) -> RigSkeleton:
        """Build from a skeleton table (names, parents, raw offsets, kinematic chains)."""
        parents = tuple(int(p) for p in parents)
        if any(p >= j for j, p in enumerate(parents) if p >= 0) or parents[0] != -1:
            raise ValueError("parents: expected a topologically sorted tree with the root first")
        raw = np.asarray(raw_offsets, dtype=np.float64).reshape(len(parents), 3)
        norms = np.linalg.norm(raw, axis=1, keepdims=True)
        dirs = np.where(norms > _EPS, raw / np.maximum(norms, _EPS), 0.0)
        if tpose:
            dirs = _tpose_arms(dirs, parents, chains)
        return cls(tuple(joint_names), parents, dirs)


def _tpose_arms(dirs: np.ndarray, parents: tuple[int, ...], chains: Sequence[Sequence[int]]) -> np.ndarray:
    """Lay every arm chain (a chain that starts off the root with a sideways first bone) along that bone."""
    out = dirs.copy()
    for chain in chains:
        if len(chain) < 3 or parents[chain[0]] < 0:
            continue  # legs and spine hang off the root
        first = out[chain[1]]
        if abs(first[1]) > 0.5:  # not sideways: a neck or spine chain
            continue
        for j in chain[2:]:
            out[j] = first
    return out


@dataclass(frozen=True)
class Rig:
    """A fitted rig: rest offsets, per-frame local rotations and root positions.

    ``local_rotations[t, j]`` rotates joint ``j``'s frame relative to its parent's (the root's is
    global); the rest pose has every rotation at identity, so joint ``j`` sits at
    ``parent + R_parent_global @ offsets[j]``.
    """

    skeleton: RigSkeleton
    offsets: np.ndarray  # [J, 3] rest offsets (metres, motion axes); offsets[0] = 0
    root_positions: np.ndarray  # [T, 3]
    local_rotations: np.ndarray  # [T, J, 3, 3]

    @property
    def frames(self) -> int:
        return int(self.root_positions.shape[0])

    def global_rotations(self) -> np.ndarray:
        """[T, J, 3, 3] rotations of each joint's frame in the world."""
        loc = self.local_rotations
        out = np.empty_like(loc)
        for j, p in enumerate(self.skeleton.parents):
            out[:, j] = loc[:, j] if p < 0 else out[:, p] @ loc[:, j]
        return out

    def joint_positions(self) -> np.ndarray:
        """[T, J, 3] forward kinematics of the rig (what a BVH/glTF player shows)."""
        glob = self.global_rotations()
        pos = np.empty((self.frames, self.skeleton.n_joints, 3))
        for j, p in enumerate(self.skeleton.parents):
            pos[:, j] = self.root_positions if p < 0 else pos[:, p] + glob[:, p] @ self.offsets[j]
        return pos

    def rest_positions(self) -> np.ndarray:
        """[J, 3] joint positions of the rest pose with the root at the origin."""
        pos = np.zeros((self.skeleton.n_joints, 3))
        for j, p in enumerate(self.skeleton.parents):
            if p >= 0:
                pos[j] = pos[p] + self.offsets[j]
        return pos


def bone_lengths(joints: np.ndarray, parents: Sequence[int], mode: str = "mean") -> np.ndarray:
    """[J] length of the bone ending at each joint (0 for the root), from ``joints`` [T, J, 3]."""
    par = np.asarray(parents)
    child = np.arange(len(par))[par >= 0]
    per_frame = np.linalg.norm(joints[:, child] - joints[:, par[child]], axis=-1)  # [T, J-1]
    if mode == "mean":
        lengths = per_frame.mean(axis=0)
    elif mode == "first":
        lengths = per_frame[0]
    else:
        raise ValueError(f"lengths: expected 'mean' or 'first', got {mode!r}")
    out = np.zeros(len(par))
    out[child] = lengths
    return out


def swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """[..., 3, 3] the smallest rotation taking the direction of ``u`` onto that of ``v``.

    Where ``v`` is (near) zero the rotation is the identity; where ``u`` and ``v`` are opposite
    it turns by 180° about an axis perpendicular to ``u``.
    """
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), _EPS)
    vn = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(vn > 1e-6, v / np.maximum(vn, _EPS), u)
    axis = np.cross(u, v)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)
    # Opposite vectors: any perpendicular axis will do; pick the one least aligned with u.
    opposite = (s < 1e-7) & (c < 0)
    if np.any(opposite):
        helper = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        alt = np.cross(u, helper)
        axis = np.where(opposite[..., None], alt, axis)
        s = np.where(opposite, 0.0, s)
    k = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    kx = _skew(k)
    eye = np.broadcast_to(np.eye(3), kx.shape)
    # Rodrigues with sin = s, cos = c (exact for the opposite case where s = 0, c = -1).
    return eye + s[..., None, None] * kx + (1.0 - c)[..., None, None] * (kx @ kx)


def kabsch(rest: np.ndarray, target: np.ndarray) -> np.ndarray:
    """[T, 3, 3] rotation R minimising sum_i |R rest_i - target[t, i]|^2 (rest [N, 3], target [T, N, 3])."""
    h = np.einsum("ni,tnj->tij", rest, target)  # sum_n rest_n target_n^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    fix = np.ones((h.shape[0], 3))
    fix[:, 2] = np.where(d == 0, 1.0, d)
    return np.swapaxes(vt, -1, -2) @ (fix[:, :, None] * np.swapaxes(u, -1, -2))


def branch_rest(vectors: np.ndarray, ideal: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Rest offsets [K, 3] of a branching joint's children that fit every frame's ``vectors`` [T, K, 3].

    The raw table's directions are idealised (the hips sit straight sideways of the pelvis), so
    no rotation of them matches a real pelvis; instead each frame is rotated onto the current
    rest shape (Kabsch) and the rest shape becomes the mean of the rotated frames, starting from
    the idealised one, which keeps the rest pose facing the same way. Lengths stay ``ideal``'s.
    """
    rest = ideal.copy()
    lengths = np.linalg.norm(ideal, axis=-1, keepdims=True)
    for _ in range(iterations):
        rot = kabsch(rest, vectors)  # [T, 3, 3]: rest -> frame
        mean = np.einsum("tji,tkj->ki", rot, vectors) / vectors.shape[0]  # mean of rot^T @ frame
        rest = mean / np.maximum(np.linalg.norm(mean, axis=-1, keepdims=True), _EPS) * lengths
    return rest


def _skew(k: np.ndarray) -> np.ndarray:
    z = np.zeros(k.shape[:-1])
    return np.stack(
        [
            np.stack([z, -k[..., 2], k[..., 1]], -1),
            np.stack([k[..., 2], z, -k[..., 0]], -1),
            np.stack([-k[..., 1], k[..., 0], z], -1),
        ],
        -2,
    )


def mirror_pairs(names: Sequence[str]) -> list[tuple[int, int]]:
    """(left, right) joint indices whose names differ only in a left/right word or suffix."""
    index = {n: i for i, n in enumerate(names)}
    pairs = []
    for n, i in index.items():
        for a, b in (("left", "right"), ("Left", "Right"), ("_l", "_r"), (".L", ".R")):
            if a in n and n.replace(a, b) in index:
                pairs.append((i, index[n.replace(a, b)]))
                break
    return pairs


def symmetric_offsets(offsets: np.ndarray, names: Sequence[str], side_axis: int = 0) -> np.ndarray:
    """Rest offsets made left/right symmetric: each pair becomes the mean of the left one and
    the mirrored right one (mirrored across ``side_axis``), the bones between the sides (spine,
    neck, head) lose their sideways part; lengths are kept."""
    out = np.asarray(offsets, dtype=np.float64).copy()
    lengths = np.linalg.norm(out, axis=-1)
    flip = np.ones(3)
    flip[side_axis] = -1.0
    paired = set()
    for left, right in mirror_pairs(names):
        mean = 0.5 * (out[left] + out[right] * flip)
        out[left], out[right] = mean, mean * flip
        lengths[left] = lengths[right] = 0.5 * (lengths[left] + lengths[right])
        paired |= {left, right}
    for j in range(1, len(out)):
        if j not in paired:
            out[j, side_axis] = 0.0
    norms = np.linalg.norm(out, axis=-1)
    scale = np.where(norms > _EPS, lengths / np.maximum(norms, _EPS), 0.0)
    return out * scale[:, None]


def fit_rig(
    joints: np.ndarray,
    skeleton: RigSkeleton,
    lengths: str | np.ndarray = "mean",
    *,
    fit_branches: bool = True,
    symmetric: bool = False,
) -> Rig:
    """Fit a rig to ``joints`` [T, J, 3] (metres).

    ``lengths`` is ``"mean"``, ``"first"`` or an explicit [J] array of bone lengths. With
    ``fit_branches`` the rest offsets of a branching joint's children are fitted to the motion
    (:func:`branch_rest`); without, they keep the skeleton's rest directions, which is right
    when the motion was built on that skeleton (HumanML3D's target skeleton, for instance).
    With ``symmetric`` the rest pose is made left/right symmetric (:func:`symmetric_offsets`):
    the clean rest pose other tools expect; the rotations then absorb the motion's asymmetry.
    """
    joints = np.asarray(joints, dtype=np.float64)
    n = skeleton.n_joints
    if joints.ndim != 3 or joints.shape[1:] != (n, 3) or joints.shape[0] == 0:
        raise ValueError(f"joints: expected [T, {n}, 3] with T >= 1, got {list(joints.shape)}")
    if not np.isfinite(joints).all():
        raise ValueError("joints: contains NaN or infinity")
    if isinstance(lengths, str):
        bone = bone_lengths(joints, skeleton.parents, lengths)
    else:
        bone = np.asarray(lengths, dtype=np.float64)
        if bone.shape != (n,):
            raise ValueError(f"lengths: expected [{n}] bone lengths, got {list(bone.shape)}")
    offsets = skeleton.rest_directions * bone[:, None]
    offsets[0] = 0.0
    for j in range(n if fit_branches else 0):
        kids = skeleton.children(j)
        if len(kids) >= 2:
            offsets[kids] = branch_rest(joints[:, kids] - joints[:, j : j + 1], offsets[kids])
    if symmetric:
        offsets = symmetric_offsets(offsets, skeleton.joint_names)

    t = joints.shape[0]
    glob = np.empty((t, n, 3, 3))
    recon = np.empty((t, n, 3))
    recon[:, 0] = joints[:, 0]
    eye = np.broadcast_to(np.eye(3), (t, 3, 3))
    for j in range(n):
        parent_rot = eye if skeleton.parents[j] < 0 else glob[:, skeleton.parents[j]]
        kids = skeleton.children(j)
        if not kids:
            glob[:, j] = parent_rot
        elif len(kids) == 1:
            c = kids[0]
            u = parent_rot @ offsets[c]
            v = joints[:, c] - recon[:, j]
            glob[:, j] = swing(u, v) @ parent_rot
        else:
            glob[:, j] = kabsch(offsets[kids], joints[:, kids] - recon[:, j : j + 1])
        for c in kids:
            recon[:, c] = recon[:, j] + glob[:, j] @ offsets[c]

    local = np.empty_like(glob)
    for j, p in enumerate(skeleton.parents):
        local[:, j] = glob[:, j] if p < 0 else np.swapaxes(glob[:, p], -1, -2) @ glob[:, j]
    return Rig(skeleton=skeleton, offsets=offsets, root_positions=joints[:, 0].copy(), local_rotations=local)


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """[..., 4] unit quaternions (x, y, z, w) of rotation matrices [..., 3, 3], sign-continuous along axis 0."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack(
        [
            np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], 1 + tr], -1),
            np.stack([1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1),
            np.stack([m[..., 0, 1] + m[..., 1, 0], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], m[..., 1, 0] - m[..., 0, 1]], -1),
        ],
        -2,
    )  # [..., 4 candidates, 4]; pick the best-conditioned one
    best = np.argmax(np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1), axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    if q.ndim == 1:
        return q if q[3] >= 0 else -q
    q[0] = np.where(q[0, ..., 3:4] < 0, -q[0], q[0])
    for i in range(1, q.shape[0]):  # neighbouring frames in one hemisphere: interpolation takes the short way
        flip = np.sum(q[i] * q[i - 1], axis=-1) < 0
        q[i] = np.where(flip[..., None], -q[i], q[i])
    return q
