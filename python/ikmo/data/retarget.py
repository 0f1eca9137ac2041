"""Source take → HumanML3D's 22 joints in metres, Y up, at 20 fps.

Steps: pick the joint map, keep only the joints it needs, resample the *local rotations* to
the target rate (slerp), run forward kinematics, blend the mapped joints, then fix units
(from the file, the map, the caller, or measured from the leg length) and the up axis
(given, or measured from the body's mean head-over-feet direction). A handedness check
catches files whose left/right labels disagree with their geometry (left-handed exports).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ikmo.data.joint_maps import HUMANML3D_JOINTS, UNITS, UP_AXES, JointMap, choose_map
from ikmo.data.mocap import MocapClip
from ikmo.errors import DataError

J = {name: i for i, name in enumerate(HUMANML3D_JOINTS)}
PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
MIRROR = tuple(
    J[n.replace("left_", "right_")] if n.startswith("left_") else J[n.replace("right_", "left_")] if n.startswith("right_") else J[n]
    for n in HUMANML3D_JOINTS
)
ADULT_LEG_M = 0.82  # hip → knee → ankle of HumanML3D's target skeleton
_UNIT_TOLERANCE = np.log(1.6)

Handedness = Literal["check", "fix", "ignore"]


@dataclass(frozen=True)
class RetargetOptions:
    fps: float = 20.0
    units: str | float | None = None  # overrides file, map and measurement
    up: str | None = None  # overrides map and measurement
    handedness: Handedness = "check"


@dataclass
class Retargeted:
    """22 HumanML3D joints ``[T, 22, 3]`` in metres, Y up, at ``fps``, and how they were found."""

    joints: np.ndarray
    fps: float
    source_fps: float
    header_fps: float | None
    map_name: str
    metres_per_unit: float
    units_from: str
    up: str
    up_from: str
    notes: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return int(self.joints.shape[0])


def _rotation_to_y_up(up: str) -> np.ndarray:
    """A proper rotation taking the ``up`` axis to +Y."""
    table = {
        "y": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "-y": [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
        "z": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
        "-z": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
        "x": [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
        "-x": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
    }
    return np.asarray(table[up], dtype=np.float64)


def leg_length(joints: np.ndarray) -> float:
    """Median over frames of hip → knee → ankle, averaged over both legs (source units)."""
    def seg(a: int, b: int) -> np.ndarray:
        return np.linalg.norm(joints[:, a] - joints[:, b], axis=-1)

    left = seg(J["left_hip"], J["left_knee"]) + seg(J["left_knee"], J["left_ankle"])
    right = seg(J["right_hip"], J["right_knee"]) + seg(J["right_knee"], J["right_ankle"])
    return float(np.median((left + right) / 2))


def measure_units(joints: np.ndarray, source: Path) -> tuple[float, str]:
    """The unit (of :data:`UNITS`) that makes the legs adult-sized."""
    leg = leg_length(joints)
    if not leg > 0:
        raise DataError(f"{source}: the mapped legs have zero length; cannot infer units (check the joint map)")
    scores = {name: abs(np.log(leg * m / ADULT_LEG_M)) for name, m in UNITS.items()}
    name = min(scores, key=scores.__getitem__)
    if scores[name] > _UNIT_TOLERANCE:
        raise DataError(
            f"{source}: cannot infer the length unit: the legs measure {leg:.4g} file units, which is no adult's leg "
            f"in any of {', '.join(UNITS)}; pass the units (--units cm, or metres per unit)"
        )
    return UNITS[name], f"measured (legs {leg * UNITS[name]:.2f} m if the file is in {name})"


def measure_up(joints: np.ndarray, source: Path) -> str:
    """The axis along which the neck sits over the ankles, on average over the take."""
    v = joints[:, J["neck"]] - (joints[:, J["left_ankle"]] + joints[:, J["right_ankle"]]) / 2
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    v = (v / np.where(n > 0, n, 1.0)).mean(axis=0)
    axis = int(np.argmax(np.abs(v)))
    if abs(v[axis]) < 0.5:
        raise DataError(
            f"{source}: cannot tell the up axis (the body is not upright on average: mean head-over-feet "
            f"direction {np.round(v, 2).tolist()}); pass it (--up y|z|-z ...)"
        )
    return ("" if v[axis] > 0 else "-") + "xyz"[axis]


#: A foot counts as planted where its ankle moves slower than this (m/s) ...
PLANTED_SPEED = 0.4
#: ... and sits within this height (m) of its lowest point over the take.
PLANTED_HEIGHT = 0.06


def planted_frames(joints: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """Per foot (``left``/``right``), the frames ``[T]`` where it stands on the ground: slow and
    near its lowest height (Y up, metres)."""
    out = {}
    for side in ("left", "right"):
        ankle = joints[:, J[f"{side}_ankle"]]
        speed = np.zeros(len(ankle))
        if len(ankle) > 1:
            step = np.linalg.norm(np.diff(ankle, axis=0), axis=-1) * fps
            speed[:-1] = step
            speed[-1] = step[-1]
        out[side] = (speed < PLANTED_SPEED) & (ankle[:, 1] < ankle[:, 1].min() + PLANTED_HEIGHT)
    return out


def handedness_score(joints: np.ndarray, fps: float = 20.0) -> float:
    """+1 when the toes point where HumanML3D's facing formula says the body faces, -1 when
    they point backwards (left and right swapped relative to the geometry).

    Judged on the frames where a foot is planted: a standing foot points the way the body faces
    in any gait, while a swinging one need not (a sprinter's feet kick up behind the body for
    most of the stride). A take with no planted frame (a jump, a seated motion) is judged on
    every frame."""
    across = (joints[:, J["right_hip"]] - joints[:, J["left_hip"]]) + (
        joints[:, J["right_shoulder"]] - joints[:, J["left_shoulder"]]
    )
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    planted = planted_frames(joints, fps)
    use_planted = sum(int(m.sum()) for m in planted.values()) >= 3
    signs = []
    for side in ("left", "right"):
        toes = joints[:, J[f"{side}_foot"]] - joints[:, J[f"{side}_ankle"]]
        toes[:, 1] = 0.0
        frames = planted[side] if use_planted else np.ones(len(toes), dtype=bool)
        dot = np.sum(forward[frames] * toes[frames], axis=-1)
        scale = np.linalg.norm(forward[frames], axis=-1) * np.linalg.norm(toes[frames], axis=-1)
        signs.append(np.sign(dot[scale > 1e-8]))
    every = np.concatenate(signs)
    return float(every.mean()) if every.size else 0.0


def check_bones(joints: np.ndarray, source: Path, map_name: str) -> None:
    """Every HumanML3D bone must have length in the first frame (the features divide by it)."""
    for child, parent in enumerate(PARENTS):
        if parent < 0:
            continue
        length = float(np.linalg.norm(joints[0, child] - joints[0, parent]))
        if length < 1e-3:
            raise DataError(
                f"{source}: joints {HUMANML3D_JOINTS[parent]!r} and {HUMANML3D_JOINTS[child]!r} coincide after mapping "
                f"with {map_name!r} (bone length {length:.2g} m); the map must put them on different source joints"
            )


def _finish(
    joints: np.ndarray,
    *,
    source: Path,
    fps: float,
    source_fps: float,
    header_fps: float | None,
    map_name: str,
    units: tuple[float, str],
    up: tuple[str | None, str],
    opts: RetargetOptions,
    notes: list[str],
) -> Retargeted:
    finite = np.isfinite(joints).reshape(len(joints), -1).all(axis=1)
    if not finite.all():
        raise DataError(f"{source}: frame {int(np.argmin(finite))} of the mapped joints holds NaN or infinity")
    metres_per_unit, units_from = units
    if opts.units is not None:
        metres_per_unit = UNITS[opts.units] if isinstance(opts.units, str) else float(opts.units)
        units_from = "given"
    if metres_per_unit is None or metres_per_unit <= 0:
        metres_per_unit, units_from = measure_units(joints, source)
    joints = joints * metres_per_unit
    up_axis, up_from = up
    if opts.up is not None:
        up_axis, up_from = opts.up.lower(), "given"
    if up_axis is None:
        up_axis, up_from = measure_up(joints, source), "measured"
    if up_axis not in UP_AXES:
        raise DataError(f"up axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
    joints = joints @ _rotation_to_y_up(up_axis).T
    check_bones(joints, source, map_name)
    if opts.handedness != "ignore":
        score = handedness_score(joints, fps)
        if score < -0.2:
            if opts.handedness == "check":
                raise DataError(
                    f"{source}: left and right look swapped (the toes point backwards relative to the facing that the "
                    f"left/right joints imply; score {score:+.2f}): a left-handed export or swapped joint names. "
                    "Fix the map, or convert with handedness='fix' to mirror the geometry onto the labels"
                )
            joints = joints * np.array([-1.0, 1.0, 1.0])
            notes.append(f"left/right geometry mirrored to match the labels (handedness score {score:+.2f})")
    return Retargeted(
        joints=joints,
        fps=fps,
        source_fps=source_fps,
        header_fps=header_fps,
        map_name=map_name,
        metres_per_unit=float(metres_per_unit),
        units_from=units_from,
        up=up_axis,
        up_from=up_from,
        notes=notes,
    )


def retarget_clip(clip: MocapClip, joint_map: JointMap | None = None, opts: RetargetOptions | None = None) -> Retargeted:
    """A parsed BVH/AMC take → :class:`Retargeted` (see the module docstring)."""
    opts = opts or RetargetOptions()
    jmap, blends = choose_map(clip.names, clip.source, joint_map)
    notes = list(clip.notes)
    if jmap.fps is not None and abs(jmap.fps - clip.fps) > 1e-6:
        notes.append(f"frame rate {jmap.fps:g} from the joint map (file says {clip.fps_header:g})")
        clip = clip.with_fps(jmap.fps)
    needed = sorted({n for b in blends.values() for n in b})
    sub = clip.subset(needed).resample(opts.fps)
    pos = sub.global_positions()
    index = {n: i for i, n in enumerate(sub.names)}
    joints = np.stack(
        [sum(w * pos[:, index[n]] for n, w in blends[j].items()) for j in HUMANML3D_JOINTS],
        axis=1,
    )
    units = (jmap.metres_per_unit or clip.metres_per_unit or 0.0, "map" if jmap.metres_per_unit else "file")
    return _finish(
        joints,
        source=clip.source,
        fps=opts.fps,
        source_fps=clip.fps,
        header_fps=clip.fps_header if clip.format == "bvh" else None,
        map_name=jmap.name,
        units=units,
        up=(jmap.up, "map"),
        opts=opts,
        notes=notes,
    )


def resample_positions(joints: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear interpolation of positions ``[T, J, 3]`` (for inputs that carry no rotations)."""
    t = joints.shape[0]
    if abs(fps_in - fps_out) < 1e-9:
        return joints
    n_out = int(np.floor((t - 1) * fps_out / fps_in + 1e-6)) + 1
    src = np.arange(n_out) * (fps_in / fps_out)
    i0 = np.minimum(np.floor(src + 1e-6).astype(np.int64), t - 1)
    w = np.clip(src - i0, 0.0, 1.0)[:, None, None]
    i1 = np.minimum(i0 + 1, t - 1)
    return joints[i0] * (1 - w) + joints[i1] * w


def retarget_joints(
    joints: np.ndarray, source: Path, fps: float, opts: RetargetOptions | None = None, metres_per_unit: float | None = 1.0
) -> Retargeted:
    """Global joints already in HumanML3D order ``[T, 22, 3]`` (e.g. a ``.npy``), at ``fps``."""
    opts = opts or RetargetOptions()
    raw = np.asarray(joints)
    if not (np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer)):
        raise DataError(f"{source}: expected an array of numbers, got dtype {raw.dtype}")
    arr = raw.astype(np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (22, 3):
        raise DataError(f"{source}: expected joints [T, 22, 3] in HumanML3D order, got shape {tuple(arr.shape)}")
    if arr.shape[0] < 2:
        raise DataError(f"{source}: needs at least 2 frames, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        frame = int(np.argmin(np.isfinite(arr).reshape(len(arr), -1).all(axis=1)))
        raise DataError(f"{source}: frame {frame} holds NaN or infinity")
    arr = resample_positions(arr, fps, opts.fps)
    return _finish(
        arr,
        source=source,
        fps=opts.fps,
        source_fps=fps,
        header_fps=None,
        map_name="humanml3d-joints",
        units=(metres_per_unit or 0.0, "assumed metres (.npy joints)" if metres_per_unit == 1.0 else "given"),
        up=(None if opts.up is None else opts.up, "given"),
        opts=opts,
        notes=[],
    )
