"""Realism and in-betweening metrics on joint positions, in pure numpy.

The text-to-motion metrics (``metrics.py``) judge a motion through a learned embedding and the
control metrics (``controls.py``) judge the controlled frames; these judge the physics of the
motion itself and the frames *between* the controls:

* :func:`jerk`, :func:`keyframe_jerk`: smoothness (third finite difference).
* :func:`foot_contact_height`: planted feet sinking into or hovering above the floor ``y = 0``.
* :func:`feet_below_floor`: feet through the floor on any frame, planted or swinging.
* :func:`bone_length_cv`: bones that stretch over time (a rigid skeleton gives 0).
* :func:`inbetween_errors`, :func:`interpolate_controls`: the LAFAN1 L2P idea (error on the
  uncontrolled frames against the real motion) and its "Interpolation" baseline.
* :func:`paired_difference`, :func:`paired_bootstrap`: comparing two methods run on the same
  motions and seeds.

Joints are ``[T, J, 3]`` or a padded batch ``[B, T, J, 3]`` with optional ``lengths``, in the
skeleton's units (HumanML3D metres, KIT millimetres); every distance returned is in **metres**
(divided by ``skeleton.units_per_metre``). A batch is pooled: each mean runs over all valid
frames of all motions, so long motions weigh more; call a function per motion for per-motion
values (as :func:`paired_bootstrap` wants).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ikmo.errors import DegenerateError, NonFiniteError, ShapeError, TooShortError
from ikmo.skeleton import Skeleton, resolve

#: Default speed (m/s, all three axes) below which the lowest foot joint counts as planted.
CONTACT_SPEED = 0.5
#: How far (m) under the floor a foot joint must be for :func:`feet_below_floor` to count its
#: frame. Real takes have none under 0 (HumanML3D's processing puts a take's lowest joint on
#: the floor); 1 cm leaves what a viewer cannot see.
FLOOR_DEPTH_M = 0.01
#: Frames either side of a keyframe that :func:`keyframe_jerk` looks at.
KEYFRAME_WINDOW = 2


# --- input checks -------------------------------------------------------------------------------


def _joints(x: np.ndarray, name: str, skeleton: Skeleton) -> np.ndarray:
    """``x`` as float64 ``[B, T, J, 3]`` (a single motion gets B = 1)."""
    arr = np.asarray(x, dtype=np.float64)
    j = skeleton.n_joints
    if arr.ndim not in (3, 4) or arr.shape[-2:] != (j, 3):
        raise ShapeError(f"{name}: expected joints [T, {j}, 3] or [B, T, {j}, 3] for {skeleton.name}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name}: holds NaN or infinity")
    return arr[None] if arr.ndim == 3 else arr


def _lengths(lengths: np.ndarray | list[int] | None, batch: int, frames: int) -> np.ndarray:
    if lengths is None:
        return np.full(batch, frames, dtype=np.int64)
    arr = np.asarray(lengths)
    if arr.shape != (batch,) or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 1) or np.any(arr > frames):
        raise ShapeError(f"lengths: expected {batch} integers in 1..{frames}, got {np.asarray(lengths).tolist()}")
    return arr.astype(np.int64)


def _mask(x: np.ndarray, name: str, batch: int, frames: int) -> np.ndarray:
    """A frame mask ``[T]`` or ``[B, T]`` as bool ``[B, T]``."""
    arr = np.asarray(x)
    if arr.ndim == 1:
        arr = arr[None]
    if arr.shape != (batch, frames) or not (arr.dtype == np.bool_ or np.isin(arr, (0, 1)).all()):
        want = f"[{frames}]" if batch == 1 else f"[{batch}, {frames}]"
        raise ShapeError(f"{name}: expected a 0/1 frame mask {want}, got shape {np.asarray(x).shape}")
    return arr.astype(bool)


def _root(skeleton: Skeleton) -> int:
    return skeleton.parents.index(-1)


def _third_difference(p: np.ndarray) -> np.ndarray:
    """``‖p(t+3) − 3p(t+2) + 3p(t+1) − p(t)‖`` per joint: ``[T, J, 3]`` → ``[T-3, J]``."""
    return np.linalg.norm(p[3:] - 3 * p[2:-1] + 3 * p[1:-2] - p[:-3], axis=-1)


# --- smoothness ---------------------------------------------------------------------------------


def jerk(
    joints: np.ndarray, skeleton: Skeleton | str, lengths: np.ndarray | list[int] | None = None, per_second: bool = False
) -> float:
    """Mean norm of the third finite difference of every joint's position: how abruptly the
    acceleration changes (constant-velocity or constant-acceleration motion gives exactly 0).

    In m/frame³; ``per_second=True`` multiplies by ``fps³`` for m/s³, which compares across
    frame rates (HumanML3D 20 fps, KIT 12.5 fps). Motions under 4 frames have no third
    difference and are skipped; :class:`TooShortError` when no motion has 4."""
    skeleton = resolve(skeleton)
    p = _joints(joints, "joints", skeleton) / skeleton.units_per_metre
    lengths = _lengths(lengths, p.shape[0], p.shape[1])
    vals = [_third_difference(p[b, :n]).ravel() for b, n in enumerate(lengths) if n >= 4]
    if not vals:
        raise TooShortError(f"joints: jerk needs at least 4 frames, got lengths {lengths.tolist()}")
    value = float(np.concatenate(vals).mean())
    return value * skeleton.fps**3 if per_second else value


def keyframe_jerk(
    joints: np.ndarray,
    pose_mask: np.ndarray,
    skeleton: Skeleton | str,
    lengths: np.ndarray | list[int] | None = None,
    per_second: bool = False,
) -> float:
    """:func:`jerk` restricted to keyframes: the mean third difference over every 4-frame stencil
    ``[t, t+3]`` that lies inside ``[k − 2, k + 2]`` of a keyframe ``k`` (``pose_mask`` true),
    i.e. the two stencils centred on each keyframe. A pose snapped into place between free
    frames kinks the path there, which the stencil sees (a V-shaped path ``|t − k|`` gives 2
    m/frame³ per metre of slope). m/frame³ (``per_second``: m/s³). NaN when no keyframe has
    a whole stencil inside its motion (no keyframes, or only at the first/last frame)."""
    skeleton = resolve(skeleton)
    p = _joints(joints, "joints", skeleton) / skeleton.units_per_metre
    batch, frames = p.shape[:2]
    mask = _mask(pose_mask, "pose_mask", batch, frames)
    lengths = _lengths(lengths, batch, frames)
    vals = []
    for b, n in enumerate(lengths):
        keys = np.flatnonzero(mask[b, :n])
        if n < 4 or keys.size == 0:
            continue
        starts = np.unique(np.concatenate([keys - KEYFRAME_WINDOW, keys - KEYFRAME_WINDOW + 1]))
        starts = starts[(starts >= 0) & (starts + 3 < n)]
        if starts.size:
            vals.append(_third_difference(p[b, :n])[starts].ravel())
    if not vals:
        return float("nan")
    value = float(np.concatenate(vals).mean())
    return value * skeleton.fps**3 if per_second else value


# --- feet and bones -----------------------------------------------------------------------------


class FootHeights(NamedTuple):
    """Floor errors of the planted frames, metres: ``penetration`` (mean depth below ``y = 0``,
    ≥ 0), ``floating`` (mean height above it, ≥ 0) and the fraction of frames found planted."""

    penetration: float
    floating: float
    contact_fraction: float


def foot_contact_height(
    joints: np.ndarray,
    skeleton: Skeleton | str,
    lengths: np.ndarray | list[int] | None = None,
    contact_speed: float = CONTACT_SPEED,
) -> FootHeights:
    """How far planted feet sink below or hover above the floor ``y = 0`` (metres).

    **Grounded contact.** In each frame ``t`` (of ``0 .. n−2``) take the lowest of the four foot
    joints (both ankles and toes, ``feet_left``/``feet_right``); the frame is a contact frame
    when that joint's speed to frame ``t+1`` (3-D, m/s) is below ``contact_speed``, and its
    height ``y_t`` is the frame's floor error. Speed alone decides contact, never height, so
    moving a motion up or down changes the errors and not the set of frames judged: shifted
    5 cm down a motion whose planted feet touch ``y = 0`` shows 5 cm penetration. Swinging
    feet and flight phases are fast and not judged; a foot held still in the air while it is
    the lowest joint (the top of a vertical jump) counts as floating.

    ``penetration`` = mean of ``max(0, −y)``, ``floating`` = mean of ``max(0, y)`` over the
    contact frames (each 0 when there are none; see ``contact_fraction``). Needs 2 frames."""
    skeleton = resolve(skeleton)
    if not contact_speed > 0:
        raise ShapeError(f"contact_speed: expected a positive speed in m/s, got {contact_speed}")
    p = _joints(joints, "joints", skeleton) / skeleton.units_per_metre
    lengths = _lengths(lengths, p.shape[0], p.shape[1])
    if lengths.max() < 2:
        raise TooShortError(f"joints: foot contact needs at least 2 frames, got lengths {lengths.tolist()}")
    feet = list(skeleton.feet_left) + list(skeleton.feet_right)
    heights, judged = [], 0
    for b, n in enumerate(lengths):
        if n < 2:
            continue
        f = p[b, :n][:, feet]  # [n, 4, 3]
        lowest = np.argmin(f[:-1, :, 1], axis=1)  # [n-1]
        rows = np.arange(n - 1)
        speed = np.linalg.norm(f[1:] - f[:-1], axis=-1)[rows, lowest] * skeleton.fps  # [n-1] m/s
        planted = speed < contact_speed
        heights.append(f[:-1, :, 1][rows, lowest][planted])
        judged += n - 1
    y = np.concatenate(heights)
    if y.size == 0:
        return FootHeights(0.0, 0.0, 0.0)
    return FootHeights(float(np.maximum(-y, 0).mean()), float(np.maximum(y, 0).mean()), y.size / judged)


def feet_below_floor(
    joints: np.ndarray, skeleton: Skeleton | str, lengths: np.ndarray | list[int] | None = None, depth: float = FLOOR_DEPTH_M
) -> float:
    """The share of frames on which a foot joint (an ankle or a toe) is more than ``depth``
    metres under the floor ``y = 0``, whatever the foot is doing. :func:`foot_contact_height`
    judges planted frames only, so a toe that sweeps 4 cm through the floor at toe-off (fast,
    hence not planted) is invisible to it and plain to anyone watching. 0 for real takes."""
    skeleton = resolve(skeleton)
    if not depth >= 0:
        raise ShapeError(f"depth: expected a depth ≥ 0 in metres, got {depth}")
    p = _joints(joints, "joints", skeleton) / skeleton.units_per_metre
    lengths = _lengths(lengths, p.shape[0], p.shape[1])
    feet = list(skeleton.feet_left) + list(skeleton.feet_right)
    below = [(p[b, :n][:, feet, 1].min(axis=1) < -depth) for b, n in enumerate(lengths)]
    return float(np.concatenate(below).mean())


class BoneLengthCV(NamedTuple):
    """Per-bone coefficient of variation of length over time (``[J-1]``, in ``skeleton.bones``
    order, dimensionless) and its mean."""

    per_bone: np.ndarray
    mean: float


def bone_length_cv(
    joints: np.ndarray, skeleton: Skeleton | str, lengths: np.ndarray | list[int] | None = None
) -> BoneLengthCV:
    """How much each bone stretches over time: std / mean of its length over the frames
    (population std), a unitless ratio; a rigid skeleton gives 0. A batch gives each motion's
    CV averaged over the motions (a CV pooled across motions would mix body sizes).
    :class:`DegenerateError` for a bone of zero mean length."""
    skeleton = resolve(skeleton)
    p = _joints(joints, "joints", skeleton)
    lengths = _lengths(lengths, p.shape[0], p.shape[1])
    parent, child = (np.array(v) for v in zip(*skeleton.bones, strict=True))
    cvs = []
    for b, n in enumerate(lengths):
        m = p[b, :n]
        bone = np.linalg.norm(m[:, child] - m[:, parent], axis=-1)  # [n, J-1]
        mean = bone.mean(axis=0)
        if np.any(mean <= 0):
            zero = [skeleton.joint_names[c] for c in child[mean <= 0]]
            raise DegenerateError(f"joints: motion {b} has zero-length bones ending at {zero}")
        cvs.append(bone.std(axis=0) / mean)
    per_bone = np.mean(cvs, axis=0)
    return BoneLengthCV(per_bone, float(per_bone.mean()))


# --- in-betweening ------------------------------------------------------------------------------


class InbetweenErrors(NamedTuple):
    """Mean joint error (metres) over the uncontrolled frames: ``global_error`` in world
    coordinates, ``pelvis_relative_error`` with each frame's root subtracted from both motions."""

    global_error: float
    pelvis_relative_error: float


def inbetween_errors(
    generated: np.ndarray,
    reference: np.ndarray,
    controlled_mask: np.ndarray,
    skeleton: Skeleton | str,
    lengths: np.ndarray | list[int] | None = None,
) -> InbetweenErrors:
    """The LAFAN1 L2P idea for control-conditioned generation: how close the frames nobody
    constrained come to the real motion the controls were taken from. ``controlled_mask``
    ``[T]``/``[B, T]`` marks frames carrying any control (trajectory or keyframe); the rest of
    each motion's valid frames are scored. Unlike LAFAN1 (norm of the whole normalised pose
    vector) the error is the mean per-joint Euclidean distance, in metres, like the control
    errors. NaN (both) when every valid frame is controlled."""
    skeleton = resolve(skeleton)
    g = _joints(generated, "generated", skeleton) / skeleton.units_per_metre
    r = _joints(reference, "reference", skeleton) / skeleton.units_per_metre
    if g.shape != r.shape:
        raise ShapeError(f"reference: expected the shape of generated {g.shape}, got {r.shape}")
    batch, frames = g.shape[:2]
    mask = _mask(controlled_mask, "controlled_mask", batch, frames)
    lengths = _lengths(lengths, batch, frames)
    free = ~mask & (np.arange(frames)[None] < lengths[:, None])  # [B, T]
    if not free.any():
        return InbetweenErrors(float("nan"), float("nan"))
    root = _root(skeleton)
    world = np.linalg.norm(g - r, axis=-1)[free]  # [N, J]
    local = np.linalg.norm((g - g[:, :, root : root + 1]) - (r - r[:, :, root : root + 1]), axis=-1)[free]
    return InbetweenErrors(float(world.mean()), float(local.mean()))


def _interp_frames(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Linear interpolation over frames of ``values [n, ...]`` from the ``known`` frames, held
    constant before the first and after the last."""
    n = values.shape[0]
    idx = np.flatnonzero(known)
    flat = values.reshape(n, -1)
    out = np.stack([np.interp(np.arange(n), idx, flat[idx, c]) for c in range(flat.shape[1])], axis=1)
    return out.reshape(values.shape)


def interpolate_controls(
    reference: np.ndarray,
    traj_mask: np.ndarray,
    pose_mask: np.ndarray,
    skeleton: Skeleton | str,
    lengths: np.ndarray | list[int] | None = None,
) -> np.ndarray:
    """The "Interpolation" baseline: a motion built from the controls alone. The pelvis (root)
    path is the reference root linearly interpolated between the trajectory frames
    (``traj_mask``), and the pelvis-relative pose is the reference's linearly interpolated
    between the keyframes (``pose_mask``); both are held constant before the first and after
    the last known frame, and the pose is added to the path. Returns joints of the reference's
    shape and units (not metres: it is a motion, not a metric); frames past a motion's length
    repeat its last frame. :class:`ShapeError` when a motion has no trajectory or no keyframe."""
    skeleton = resolve(skeleton)
    single = np.asarray(reference).ndim == 3
    ref = _joints(reference, "reference", skeleton)
    batch, frames = ref.shape[:2]
    traj = _mask(traj_mask, "traj_mask", batch, frames)
    pose = _mask(pose_mask, "pose_mask", batch, frames)
    lengths = _lengths(lengths, batch, frames)
    root = _root(skeleton)
    out = np.empty_like(ref)
    for b, n in enumerate(lengths):
        for name, m in (("traj_mask", traj), ("pose_mask", pose)):
            if not m[b, :n].any():
                raise ShapeError(f"{name}: motion {b} has no controlled frame among its {n} frames")
        path = _interp_frames(ref[b, :n, root], traj[b, :n])  # [n, 3]
        rel = _interp_frames(ref[b, :n] - ref[b, :n, root : root + 1], pose[b, :n])  # [n, J, 3]
        out[b, :n] = path[:, None] + rel
        out[b, n:] = out[b, n - 1]
    return out[0] if single else out


# --- comparing methods --------------------------------------------------------------------------


def _paired(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a − b`` for two 1-D per-motion metric arrays of the same motions."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    for name, v in (("a", x), ("b", y)):
        if v.ndim != 1 or v.size == 0:
            raise ShapeError(f"{name}: expected a non-empty 1-D array of per-motion values, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise NonFiniteError(f"{name}: holds NaN or infinity (drop those motions from both methods)")
    if x.shape != y.shape:
        raise ShapeError(f"b: expected the shape of a {x.shape} (the same motions and seeds), got {y.shape}")
    return x - y


def paired_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Mean of ``a − b`` over motions, where ``a`` and ``b`` are one metric of two methods run on
    the same motions with the same seeds (in the metric's unit); pairing cancels the spread
    between motions, which dwarfs most method differences."""
    return float(_paired(a, b).mean())


def paired_bootstrap(a: np.ndarray, b: np.ndarray, n: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """``(mean, lo, hi)``: :func:`paired_difference` and its 95 % percentile bootstrap interval
    (``n`` resamples of the motions, with replacement, from ``numpy.random.default_rng(seed)``)."""
    if not (isinstance(n, int | np.integer) and n >= 1):
        raise ShapeError(f"n: expected a positive number of resamples, got {n!r}")
    d = _paired(a, b)
    rng = np.random.default_rng(seed)
    means = np.empty(n)
    chunk = max(1, 2_000_000 // d.size)  # bound the index matrix's memory
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        means[start:stop] = d[rng.integers(0, d.size, size=(stop - start, d.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(d.mean()), float(lo), float(hi)


__all__ = [
    "CONTACT_SPEED",
    "KEYFRAME_WINDOW",
    "BoneLengthCV",
    "FootHeights",
    "InbetweenErrors",
    "bone_length_cv",
    "foot_contact_height",
    "inbetween_errors",
    "interpolate_controls",
    "jerk",
    "keyframe_jerk",
    "paired_bootstrap",
    "paired_difference",
]
