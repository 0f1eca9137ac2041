"""Motion Design Agent: keyframe poses from files, images and names; their frames and facing.

``SRC@FRAME`` arguments name a pose source and, optionally, when it happens: ``photo.jpg@40``
(frame 40), ``pose.npy@2.5s`` (2.5 s = frame 50), ``pose:kick@100`` (a library pose). Sources:

* an image (``.jpg .jpeg .png .bmp .webp .tif .tiff``): the default estimator (MediaPipe);
* ``.npy``: a ``[22, 3]`` pose in metres (HumanML3D axes, y above the floor);
* ``.json``: ``{"pose": [[x, y, z], ...]}``, a bare 22×3 list, or SMPL parameters;
* ``.npz``: a ``pose``/``joints`` array, or SMPL parameters (``global_orient``, ``body_pose``,
  ``betas``) which go through :class:`~ikmo.agents.estimators.SmplPoseEstimator`;
* ``pose:NAME``: :mod:`ikmo.agents.poses` (stand, t-pose, arms-up, squat, lunge-left, kick-right, ...).

Temporal placement (:func:`place_frames`): keyframes keep the order given; frames the user
states are kept; the others are spread evenly over the time between their neighbours (the
motion's start and end at the edges), but never closer than the pose change needs at a
natural limb speed (:data:`COMFORT_SPEED`).

Facing (:func:`orient_pose`): a keyframe on a path is turned about the vertical to face the
path's direction of travel at its frame and moved onto the path point; without a path it
faces +Z, the direction the training motions start in. Heights are never changed.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikmo.agents.estimators import PoseEstimate, PoseEstimator
from ikmo.agents.geometry import (
    bone_lengths,
    check_pose,
    facing_yaw,
    neutral_pose,
    place_on_floor,
    rescale_to_skeleton,
    rot_y,
    set_facing,
    target_bone_lengths,
)
from ikmo.errors import MissingResourceError, SpecError
from ikmo.skeleton import HUMANML3D

if TYPE_CHECKING:
    from ikmo.spec import MotionSpec

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff"}
COMFORT_SPEED = 1.5  # m/s: how fast a limb moves relative to the pelvis at a natural pace
MIN_GAP_FRAMES = 10  # 0.5 s between keyframes at least, even for small changes
FPS = HUMANML3D.fps


@dataclass
class KeyframeRequest:
    """One ``--keyframe`` argument: a pose source and, optionally, its frame."""

    source: str
    frame: int | None = None
    description: str | None = None
    pose: np.ndarray | None = field(default=None, repr=False)  # already loaded (video frames, tests)


def parse_keyframe_arg(text: str, *, fps: float = FPS) -> KeyframeRequest:
    """Parse ``POSE_OR_IMAGE[@FRAME]``; FRAME is a frame index or seconds with an ``s`` (``@2.5s``)."""
    text = text.strip()
    if not text:
        raise SpecError("empty --keyframe; expected POSE_OR_IMAGE@FRAME, e.g. photo.jpg@40")
    src, at, when = text.rpartition("@")
    if not at:
        return KeyframeRequest(source=text)
    when = when.strip().lower()
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*(s|sec|secs|seconds|f|frame|frames)?", when)
    if not m or not src:
        raise SpecError(f"--keyframe {text!r}: expected POSE_OR_IMAGE@FRAME (frame index, or seconds like @2.5s)")
    value, unit = float(m.group(1)), m.group(2) or "f"
    if unit.startswith("s"):
        frame = round(value * fps)
    else:
        if value != int(value):
            raise SpecError(f"--keyframe {text!r}: frame {when} is not a whole number (write seconds as @{when}s)")
        frame = int(value)
    return KeyframeRequest(source=src, frame=frame)


def load_pose(source: str | Path, *, estimator: PoseEstimator | None = None, smpl_model: str | Path | None = None) -> np.ndarray:
    """A ``[22, 3]`` float32 pose from a pose file, an image (default estimator) or ``pose:NAME``."""
    return load_pose_estimate(source, estimator=estimator, smpl_model=smpl_model).pose


def load_pose_estimate(
    source: str | Path, *, estimator: PoseEstimator | None = None, smpl_model: str | Path | None = None
) -> PoseEstimate:
    """Like :func:`load_pose`, keeping what the estimator noted (people found, guessed joints)."""
    text = str(source)
    if text.startswith("pose:"):
        from ikmo.agents.poses import library_pose

        return PoseEstimate(pose=library_pose(text[5:]), source=text, estimator="library")
    path = Path(text)
    suffix = path.suffix.lower()
    if not path.is_file():
        raise MissingResourceError(f"keyframe source {path} not found (expected an image, a .npy/.json/.npz pose, or pose:NAME)")
    if suffix in IMAGE_SUFFIXES:
        from ikmo.agents.estimators import load_image

        load_image(path)  # a damaged file is reported now, before an estimator loads
        if estimator is None:
            from ikmo.agents.estimators import default_estimator

            estimator = default_estimator()
        return estimator.estimate(path, source=str(path))
    if suffix == ".npy":
        arr = np.load(path, allow_pickle=False)
        return _pose_file(arr, str(path))
    if suffix in (".json", ".npz"):
        data: Any
        if suffix == ".json":
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
            except json.JSONDecodeError as e:
                raise SpecError(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from None
        else:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        if isinstance(data, dict) and "body_pose" in data:
            from ikmo.agents.estimators import SmplPoseEstimator

            return SmplPoseEstimator(smpl_model).estimate(data, source=str(path))
        if isinstance(data, dict):
            for key in ("pose", "joints", "keypoints"):
                if key in data:
                    return _pose_file(np.asarray(data[key], dtype=np.float64), str(path))
            raise SpecError(f"{path}: expected a 'pose' (22×3) entry or SMPL parameters (global_orient, body_pose); found keys {sorted(data)}")
        return _pose_file(np.asarray(data, dtype=np.float64), str(path))
    raise SpecError(f"keyframe source {path}: unknown file type {suffix!r}; expected an image, .npy, .json, .npz or pose:NAME")


def _pose_file(arr: np.ndarray, where: str) -> PoseEstimate:
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim == 3 and arr.shape[0] == 1:
        arr = arr[0]
    pose = check_pose(arr, where)
    notes = []
    ratio = np.median(bone_lengths(pose)[1:] / target_bone_lengths()[1:])
    if ratio > 100:
        raise SpecError(f"{where}: bones are {ratio:.0f}× the HumanML3D skeleton's; poses are in metres (divide millimetres by 1000)")
    dev = np.abs(bone_lengths(pose)[1:] / target_bone_lengths()[1:] - 1).max()
    if dev > 0.02:
        pose = rescale_to_skeleton(pose)
        notes.append(f"{where}: bone lengths rescaled to the HumanML3D skeleton (they differed by up to {dev:.0%})")
    if pose[:, 1].min() < -0.05:
        pose = place_on_floor(pose)
        notes.append(f"{where}: the pose went below the floor (pelvis-centred?); stood it on the floor")
    return PoseEstimate(pose=pose.astype(np.float32), source=where, estimator="file", notes=notes)


def frames_needed(a: np.ndarray, b: np.ndarray, *, fps: float = FPS) -> int:
    """Frames a person needs to go from pose ``a`` to pose ``b`` at a natural pace."""
    la = (a - a[0]) @ rot_y(-facing_yaw(a)).T
    lb = (b - b[0]) @ rot_y(-facing_yaw(b)).T
    move = float(np.linalg.norm(lb - la, axis=-1).max())
    rise = abs(float(b[0, 1] - a[0, 1]))
    seconds = max(move / COMFORT_SPEED, rise / 0.8)
    return max(MIN_GAP_FRAMES, math.ceil(seconds * fps))


def place_frames(poses: Sequence[np.ndarray], frames: Sequence[int | None], *, length: int, fps: float = FPS) -> list[int]:
    """Frame of every keyframe (see the module docstring). Raises :class:`SpecError` when they cannot fit."""
    n = len(poses)
    out: list[int | None] = list(frames)
    for i, f in enumerate(out):
        if f is not None and not 0 <= f < length:
            raise SpecError(f"keyframe {i + 1} is at frame {f}, outside the motion (0–{length - 1}); move it or raise --length")
    fixed = [i for i, f in enumerate(out) if f is not None]
    for a, b in itertools.pairwise(fixed):
        if out[b] <= out[a]:  # type: ignore[operator]
            raise SpecError(
                f"keyframe {b + 1} (frame {out[b]}) comes after keyframe {a + 1} (frame {out[a]}) in the order given; "
                "give keyframes in time order"
            )
    rest = neutral_pose()
    i = 0
    while i < n:
        if out[i] is not None:
            i += 1
            continue
        j = i
        while j < n and out[j] is None:
            j += 1
        # Run i..j-1 is unplaced; neighbours i-1 (or the start) and j (or the end).
        lo = out[i - 1] if i > 0 else 0
        lo_pose = poses[i - 1] if i > 0 else rest
        hi = out[j] if j < n else length - 1
        k = j - i
        gaps = [frames_needed(lo_pose if m == i else poses[m - 1], poses[m], fps=fps) for m in range(i, j)]
        if i == 0:
            gaps[0] = 0 if k == 1 and j == n else gaps[0]  # a lone keyframe may sit anywhere
        tail = frames_needed(poses[j - 1], poses[j], fps=fps) if j < n else 0
        span = hi - lo  # type: ignore[operator]
        ideal = [lo + (m + 1) * span / (k + 1) for m in range(k)]  # type: ignore[operator]
        placed: list[int] = []
        prev = lo
        for m in range(k):
            f = max(round(ideal[m]), prev + gaps[m])  # type: ignore[operator]
            placed.append(f)
            prev = f
        limit = hi - tail
        if placed[-1] > limit:
            # Push back from the right edge.
            placed[-1] = limit
            for m in range(k - 2, -1, -1):
                placed[m] = min(placed[m], placed[m + 1] - gaps[m + 1])
            if placed[0] < lo + gaps[0]:  # type: ignore[operator]
                need = sum(gaps) + tail
                raise SpecError(
                    f"keyframes {i + 1}–{j} need at least {need} frames ({need / fps:.1f} s) for their pose changes "
                    f"between frames {lo} and {hi}, but there are only {span}; lengthen the motion, drop a keyframe "
                    "or give frames explicitly"
                )
        for m, f in enumerate(placed):
            out[i + m] = int(f)
        i = j
    return [int(f) for f in out]  # type: ignore[arg-type]


def orient_pose(
    pose: np.ndarray, frame: int, points: np.ndarray | None, mask: np.ndarray | None, heading: np.ndarray | None
) -> tuple[np.ndarray, str]:
    """Turn a pose to face along the path at ``frame`` and move it onto the path point.

    Frames outside the controlled part of the path use the nearest controlled frame's heading.
    Without a path the pose faces +Z with its pelvis above the origin. Returns the pose and a
    note of what was done.
    """
    p = np.asarray(pose, dtype=np.float64)
    if points is None or mask is None or heading is None or not mask.any():
        out = set_facing(p, 0.0)
        out[:, [0, 2]] -= out[0, [0, 2]]
        return out.astype(np.float32), "faces +Z (no path)"
    idx = np.flatnonzero(mask)
    near = int(idx[np.argmin(np.abs(idx - frame))])
    yaw = float(heading[near])
    out = set_facing(p, yaw)
    out[:, [0, 2]] += points[near, [0, 2]] - out[0, [0, 2]]
    return out.astype(np.float32), f"turned to face the path ({math.degrees(yaw):.0f}°) at frame {near}"


def add_keyframes(spec: MotionSpec, requests: Sequence[KeyframeRequest], *, estimator: PoseEstimator | None = None) -> MotionSpec:
    """``spec`` with the poses of ``requests`` (images, pose files, ``pose:NAME``) added as
    keyframes at their frames, each turned to face along the spec's path and put on it, as
    ``ikmo plan`` places them: ``ikmo generate --spec S --keyframe photo.jpg@40`` and the
    images ``ikmo serve`` receives from the Blender add-on."""
    from ikmo.agents.captions import describe_pose
    from ikmo.spec import Keyframe, MotionSpec

    if not requests:
        return spec
    points, mask, heading = spec.trajectory_arrays() if spec.trajectory is not None else (None, None, None)
    added, notes = [], []
    for req in requests:
        if req.frame is None:
            raise SpecError(f"keyframe {req.source}: give its frame (SOURCE@FRAME) when adding it to a spec")
        est = load_pose_estimate(req.source, estimator=estimator)
        oriented, how = orient_pose(est.pose, req.frame, points, mask, heading)
        notes += [*est.notes, f"{req.source}: {how}"]
        added.append(
            Keyframe(
                frame=req.frame,
                pose=[tuple(round(float(v), 5) for v in row) for row in oriented],  # type: ignore[misc]
                source=req.source,
                description=req.description or describe_pose(oriented),
                guessed_joints=est.guessed_joints,
                joint_mask=est.joint_mask if est.guessed_joints else None,
            )
        )
    data = spec.model_dump(mode="json")
    data["keyframes"] = sorted([*data["keyframes"], *(k.model_dump(mode="json") for k in added)], key=lambda k: k["frame"])
    data["provenance"]["notes"] = [*data["provenance"].get("notes", []), *notes]
    data["provenance"]["inputs"] = sorted({*data["provenance"].get("inputs", []), *(r.source for r in requests if not r.source.startswith("pose:"))})
    return MotionSpec.from_data(data, where="spec with added keyframes")
