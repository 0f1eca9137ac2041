"""``MotionSpec``: the one validated description of a motion that planning hands to generation.

A spec holds a text prompt (and texts per frame range), a length in frames (20 fps, at most
1 200; beyond the model's 196 in overlapping windows), keyframe poses at frames, joint paths, a pelvis trajectory (dense points or parametric segments) and provenance. It is plain
JSON with a published JSON Schema (``ikmo plan --schema``): a user can write one by hand, an
LLM can produce one, ``ikmo plan`` builds one from images and words, and ``ikmo generate
--spec`` consumes it through :meth:`MotionSpec.to_controls`.

Semantics the generator relies on (HumanML3D world frame: metres, Y up, the motion starts at
the origin facing +Z):

* ``trajectory``: positions of the pelvis (joint 0) per frame; ``y`` is the pelvis height
  above the floor. Frames without a point are not controlled.
* ``keyframes[].pose``: 22 global joint positions. ``x``/``z`` placement does not matter (the
  generator aligns the pose root onto the trajectory or its own root), ``y`` values are
  absolute heights (feet on the floor at y ≈ 0), and the pose's facing is the facing wanted
  at that frame (``ikmo plan`` turns poses to face along the path).

Validation rejects what cannot be generated, with a message saying what to change: frames
outside the motion, NaN, poses on another scale or below the floor, keyframes closer in time
than their pose change allows, trajectories faster than a person can move, and pelvis heights
that contradict the keyframes.
"""

from __future__ import annotations

import itertools
import json
import re
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ikmo.agents import trajectory as traj_mod
from ikmo.agents.geometry import (
    bone_lengths,
    check_pose,
    facing_yaw,
    standing_pelvis_height,
    target_bone_lengths,
)
from ikmo.errors import MissingResourceError, SpecError
from ikmo.skeleton import HUMANML3D
from ikmo.utils.atomic import write_text_atomic

if TYPE_CHECKING:
    from ikmo.control import Controls

FPS = HUMANML3D.fps  # 20
MAX_FRAMES = HUMANML3D.max_frames  # 196: the model's window
MAX_LENGTH = 1200  # frames (60 s): longer specs are generated as overlapping windows (ikmo.long)
N_JOINTS = HUMANML3D.n_joints  # 22

# Physical limits. Errors mean "no person can do this"; warnings mean "the model has rarely seen it".
MAX_PELVIS_SPEED = 10.0  # m/s horizontally (sprinters peak near 12 m/s; HumanML3D runs are far slower)
WARN_PELVIS_SPEED = 3.5  # m/s: faster than nearly all HumanML3D motions
MAX_VERTICAL_SPEED = 4.0  # m/s for the pelvis going up or down (a jump's take-off is ~3 m/s)
MAX_LIMB_SPEED = 8.0  # m/s of a joint relative to the pelvis, averaged between two keyframes
MIN_PELVIS_HEIGHT, MAX_PELVIS_HEIGHT = 0.0, 2.5  # metres above the floor
MAX_HEIGHT_MISMATCH = 0.15  # metres between a keyframe's pelvis and the trajectory at its frame
START_TOLERANCE = 0.05  # metres: a frame-0 trajectory point further from the origin cannot be met
BONE_TOLERANCE = 0.25  # relative deviation from the HumanML3D bone lengths still accepted
#: The bones (by child joint) checked one by one, thighs, shins, upper arms and forearms, each
#: within LIMB_TOLERANCE of HumanML3D's at the pose's own scale.
LIMB_BONES = np.array([4, 5, 7, 8, 18, 19, 20, 21])
LIMB_TOLERANCE = 0.5
MAX_BODY_REACH = 1.3  # metres from the pelvis: a raised hand is ~1.0 m above it
MAX_JOINT_SPEED = 14.0  # m/s of a joint in either frame (a thrown hand peaks near 12 m/s)


Vec3 = tuple[float, float, float]


class Keyframe(BaseModel):
    """A full-body pose the motion must pass through at ``frame``."""

    model_config = ConfigDict(extra="forbid")

    frame: int = Field(..., ge=0, description=f"frame index (0-based, {FPS:g} fps)")
    pose: list[Vec3] = Field(
        ...,
        min_length=N_JOINTS,
        max_length=N_JOINTS,
        description="22 joint positions in metres (HumanML3D order and axes: Y up, facing +Z at rest); "
        "y is the absolute height above the floor, x/z placement does not matter",
    )
    source: str | None = Field(None, description="where the pose came from: an image, video time, pose file or library name")
    description: str | None = Field(None, description="the pose in words, e.g. 'arms raised above the head'")
    guessed_joints: list[str] = Field(default_factory=list, description="joints the estimator could not see and guessed")
    joint_mask: list[bool] | None = Field(
        None, min_length=N_JOINTS, max_length=N_JOINTS, description="which joints to control (default: all)"
    )

    @field_validator("pose")
    @classmethod
    def _finite_pose(cls, v: list[Vec3]) -> list[Vec3]:
        check_pose(v, "pose")
        return v

    @field_validator("guessed_joints")
    @classmethod
    def _known_joints(cls, v: list[str]) -> list[str]:
        unknown = [j for j in v if j not in HUMANML3D.joint_names]
        if unknown:
            raise ValueError(f"unknown joint name(s) {unknown}; expected HumanML3D names such as 'left_wrist'")
        return v

    def array(self) -> np.ndarray:
        """The pose as a ``[22, 3]`` float32 array."""
        return np.asarray(self.pose, dtype=np.float32)

    def target_joints(self) -> np.ndarray:
        """``[22]`` bool: the joints generation holds to this pose (``joint_mask``, default
        all, less ``guessed_joints``); the pelvis always, since Align places the pose by it."""
        mask = np.ones(N_JOINTS, bool) if self.joint_mask is None else np.asarray(self.joint_mask, bool)
        guessed = [HUMANML3D.joint_names.index(name) for name in self.guessed_joints]
        mask[guessed] = False
        mask[0] = True
        return mask


class JointPath(BaseModel):
    """Targets of one joint at some frames: in the world frame (``joint_paths``: metres, Y up,
    the motion starting at the origin facing +Z) or in the body frame (``body_paths``: relative to
    the pelvis and its heading, x to the body's left, y up from the pelvis, z forward)."""

    model_config = ConfigDict(extra="forbid")

    joint: str = Field(..., description="HumanML3D joint name, e.g. 'right_wrist' or 'left_foot'")
    frames: list[int] = Field(..., min_length=1, description=f"frame indices (0-based, {FPS:g} fps), one per point")
    points: list[Vec3] = Field(..., min_length=1, description="one [x, y, z] target in metres per frame")
    source: str | None = Field(None, description="the file the path came from")

    @field_validator("joint")
    @classmethod
    def _known_joint(cls, v: str) -> str:
        if v not in HUMANML3D.joint_names:
            raise ValueError(f"unknown joint {v!r}; the joints are: {', '.join(HUMANML3D.joint_names)}")
        return v

    @field_validator("points")
    @classmethod
    def _finite_points(cls, v: list[Vec3]) -> list[Vec3]:
        for i, p in enumerate(v):
            if not np.isfinite(np.asarray(p, dtype=np.float64)).all():
                raise ValueError(f"point {i} holds NaN or infinity")
        return v

    @model_validator(mode="after")
    def _paired(self) -> JointPath:
        if len(self.frames) != len(self.points):
            raise ValueError(f"{len(self.frames)} frames but {len(self.points)} points; give one point per frame")
        if len(set(self.frames)) != len(self.frames):
            raise ValueError("a frame is listed twice; give each frame one point")
        if min(self.frames) < 0:
            raise ValueError(f"frame {min(self.frames)} is negative; frames count from 0")
        return self

    @property
    def index(self) -> int:
        return HUMANML3D.joint_names.index(self.joint)

    def array(self) -> np.ndarray:
        return np.asarray(self.points, dtype=np.float32)


class DenseTrajectory(BaseModel):
    """Pelvis positions per frame; ``null`` frames are not controlled."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["dense"] = "dense"
    points: list[Vec3 | None] = Field(..., description="one [x, y, z] (metres) or null per frame of the motion")

    @field_validator("points")
    @classmethod
    def _finite_points(cls, v: list[Vec3 | None]) -> list[Vec3 | None]:
        for i, p in enumerate(v):
            if p is not None and not np.isfinite(np.asarray(p, dtype=np.float64)).all():
                raise ValueError(f"point at frame {i} holds NaN or infinity")
        return v


class GroundTrajectory(BaseModel):
    """A ground path per frame (a curve drawn in Blender, a path from a game engine): the
    pelvis height is not given but follows the skeleton's standing height and the keyframes,
    as for segments."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["ground"] = "ground"
    points: list[tuple[float, float] | None] = Field(..., description="one [x, z] (metres) or null per frame of the motion")
    height: float | None = Field(None, gt=0, description="pelvis height in metres (default: the skeleton's standing height)")
    follow_keyframe_heights: bool = Field(True, description="ease the pelvis height to each keyframe's pelvis height")

    @field_validator("points")
    @classmethod
    def _finite_points(cls, v: list[tuple[float, float] | None]) -> list[tuple[float, float] | None]:
        for i, p in enumerate(v):
            if p is not None and not np.isfinite(np.asarray(p, dtype=np.float64)).all():
                raise ValueError(f"point at frame {i} holds NaN or infinity")
        return v


class SegmentTrajectory(BaseModel):
    """A pelvis path made of parametric segments (see :mod:`ikmo.agents.trajectory`)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["segments"] = "segments"
    segments: list[traj_mod.Segment] = Field(..., min_length=1)
    start: tuple[float, float] = Field((0.0, 0.0), description="(x, z) start point in metres")
    heading: float = Field(0.0, description="start heading in degrees: 0 faces +Z, 90 faces +X (the body's left)")
    height: float | None = Field(None, description="pelvis height in metres (default: the skeleton's standing height)")
    speed: float | None = Field(None, gt=0, description="m/s for segments that give neither speed nor duration")
    follow_keyframe_heights: bool = Field(True, description="ease the pelvis height to each keyframe's pelvis height")


Trajectory = Annotated[DenseTrajectory | GroundTrajectory | SegmentTrajectory, Field(discriminator="kind")]


class Facing(BaseModel):
    """Which way the body faces at a frame: its hips and shoulders, turned about the vertical."""

    model_config = ConfigDict(extra="forbid")

    frame: int = Field(..., ge=0, description=f"frame index (0-based, {FPS:g} fps)")
    heading: float = Field(
        ..., description="degrees about the vertical, counter-clockwise seen from above: 0 faces +Z (where every motion "
        "starts facing), 90 faces +X (the start's left), 180 faces back"
    )

    @field_validator("heading")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not np.isfinite(v):
            raise ValueError("heading holds NaN or infinity; give degrees")
        return float(v)


class TextSegment(BaseModel):
    """What the person does over frames ``start..stop-1`` of a long motion."""

    model_config = ConfigDict(extra="forbid")

    text: str = Field(..., min_length=1)
    start: int = Field(..., ge=0)
    stop: int = Field(..., ge=1)

    @model_validator(mode="after")
    def _ordered(self) -> TextSegment:
        if self.stop <= self.start:
            raise ValueError(f"stop {self.stop} must come after start {self.start}")
        return self


class Provenance(BaseModel):
    """Who made the spec from what; free-form extras are kept."""

    model_config = ConfigDict(extra="allow")

    created_by: str = "ikmo"
    planner: str = Field("hand-written", description="'rule-based', 'llm:<model>' or 'hand-written'")
    request: str | None = Field(None, description="the user's words")
    inputs: list[str] = Field(default_factory=list, description="images, videos and pose files used")
    estimator: str | None = None
    notes: list[str] = Field(default_factory=list, description="decisions and warnings made while planning")
    created: str = Field(default_factory=lambda: datetime.now(UTC).isoformat(timespec="seconds"))


class MotionSpec(BaseModel):
    """Text + keyframes + trajectory, validated (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", title="IKMo MotionSpec")

    version: Literal[1] = 1
    prompt: str = Field(..., min_length=1, description="what the person does, in words")
    length: int = Field(
        ..., ge=2, le=MAX_LENGTH,
        description=f"motion length in frames at {FPS:g} fps (at most {MAX_LENGTH}; beyond {MAX_FRAMES} in overlapping windows)",
    )  # fmt: skip
    texts: list[TextSegment] = Field(
        default_factory=list, description="text per frame range of a long motion (the prompt covers the rest); each starts a window"
    )
    keyframes: list[Keyframe] = Field(default_factory=list)
    trajectory: Trajectory | None = None
    joint_paths: list[JointPath] = Field(
        default_factory=list, description="world-frame targets of any joints (a foot on a stepping stone)"
    )
    body_paths: list[JointPath] = Field(
        default_factory=list,
        description="targets relative to the pelvis and its heading (x left, y up, z forward; a wrist circling in front of the chest)",
    )
    facing: list[Facing] = Field(default_factory=list, description="the body's heading at frames (a sidestep, walking backwards)")
    provenance: Provenance = Field(default_factory=Provenance)

    @field_validator("prompt")
    @classmethod
    def _prompt_words(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("the prompt is empty; describe the motion in words")
        return v.strip()

    @model_validator(mode="after")
    def _consistent(self) -> MotionSpec:
        errors = _check(self)[0]
        if errors:
            raise ValueError("\n".join(errors))
        return self

    # --- I/O -------------------------------------------------------------------------------

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The published JSON Schema (draft 2020-12)."""
        schema = cls.model_json_schema()
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}

    @classmethod
    def from_json(cls, text: str, *, where: str = "spec") -> MotionSpec:
        """Parse and validate JSON text; errors become :class:`SpecError` naming ``where``."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise SpecError(f"{where}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
        return cls.from_data(data, where=where)

    @classmethod
    def from_data(cls, data: Any, *, where: str = "spec") -> MotionSpec:
        try:
            return cls.model_validate(data)
        except ValidationError as e:
            raise SpecError(f"{where} is not a valid MotionSpec:\n{format_validation_error(e)}") from None

    @classmethod
    def load(cls, path: str | Path) -> MotionSpec:
        """Read a spec file (JSON)."""
        p = Path(path)
        if not p.is_file():
            raise MissingResourceError(f"spec file {p} not found")
        return cls.from_json(p.read_text(encoding="utf-8"), where=str(p))

    def to_json(self) -> str:
        """Readable JSON: one line per pose joint or trajectory point."""
        text = json.dumps(self.model_dump(mode="json", by_alias=True), indent=2)
        # Put innermost number lists (xyz triples, masks) on one line.
        return re.sub(r"\[\s+([-\d.eE+,\s]+?|(?:true|false|,|\s)+?)\s+\]", lambda m: "[" + re.sub(r"\s+", " ", m.group(1)) + "]", text)

    def save(self, path: str | Path) -> Path:
        """Write the spec as JSON, atomically."""
        write_text_atomic(path, self.to_json() + "\n")
        return Path(path)

    # --- derived arrays --------------------------------------------------------------------

    @property
    def fps(self) -> float:
        return FPS

    def trajectory_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points [T,3] float32, mask [T] bool, heading [T] radians) of the trajectory."""
        return _trajectory_arrays(self)

    def warnings(self) -> list[str]:
        """Things that are allowed but worth a look (speeds the model rarely saw, guessed joints)."""
        return _check(self)[1]

    def to_controls(self) -> Controls:
        """The generator's controls (a batch of one, ``length`` frames). A keyframe's joints
        are targets unless its ``joint_mask`` leaves them out or it lists them in
        ``guessed_joints``: a guess the estimator made for a joint it could not see is not
        enforced."""
        from ikmo.control import Controls

        T = self.length
        traj, traj_mask, _ = self.trajectory_arrays()
        poses = np.zeros((T, N_JOINTS, 3), dtype=np.float32)
        pose_mask = np.zeros(T, dtype=bool)
        joint_mask = np.ones((T, N_JOINTS), dtype=bool)
        for kf in self.keyframes:
            poses[kf.frame] = kf.array()
            pose_mask[kf.frame] = True
            joint_mask[kf.frame] = kf.target_joints()
        traj = np.where(traj_mask[:, None], traj, 0.0).astype(np.float32)
        controls = Controls.from_numpy(traj, traj_mask, poses, pose_mask, joint_mask)
        extra = {}
        for kind, paths in (("world_path", self.joint_paths), ("body_path", self.body_paths)):
            if not paths:
                continue
            target = np.zeros((T, N_JOINTS, 3), np.float32)
            mask = np.zeros((T, N_JOINTS), bool)
            for path in paths:
                target[path.frames, path.index] = path.array()
                mask[path.frames, path.index] = True
            extra[kind], extra[f"{kind}_mask"] = _as_tensor(target)[None], _as_tensor(mask)[None]
        if self.facing:
            heading = np.zeros(T, np.float32)
            mask = np.zeros(T, bool)
            for f in self.facing:
                heading[f.frame], mask[f.frame] = np.radians(f.heading), True
            extra["facing"], extra["facing_mask"] = _as_tensor(heading)[None], _as_tensor(mask)[None]
        return replace(controls, **extra) if extra else controls  # replace validates the paths and headings


def _as_tensor(a: np.ndarray):  # torch is imported lazily
    import torch

    return torch.from_numpy(np.ascontiguousarray(a))


def _trajectory_arrays(spec: MotionSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    T = spec.length
    tr = spec.trajectory
    if tr is None:
        return np.zeros((T, 3), np.float32), np.zeros(T, bool), np.zeros(T, np.float32)
    if isinstance(tr, DenseTrajectory):
        if len(tr.points) != T:
            raise SpecError(f"trajectory.points has {len(tr.points)} entries but the motion has {T} frames; give one point (or null) per frame")
        mask = np.array([p is not None for p in tr.points], dtype=bool)
        pts = np.array([p if p is not None else (0.0, 0.0, 0.0) for p in tr.points], dtype=np.float32)
        heading = np.array([traj_mod.heading_at(pts, mask, t) for t in range(T)], dtype=np.float32)
        return pts, mask, heading
    if isinstance(tr, GroundTrajectory):
        if len(tr.points) != T:
            raise SpecError(f"trajectory.points has {len(tr.points)} entries but the motion has {T} frames; give one [x, z] (or null) per frame")
        mask = np.array([p is not None for p in tr.points], dtype=bool)
        h = standing_pelvis_height() if tr.height is None else tr.height
        pts = np.array([(p[0], h, p[1]) if p is not None else (0.0, 0.0, 0.0) for p in tr.points], dtype=np.float32)
        if tr.follow_keyframe_heights and spec.keyframes:
            pts = traj_mod.apply_keyframe_heights(pts, mask, {k.frame: float(k.pose[0][1]) for k in spec.keyframes}, fps=FPS)
        heading = np.array([traj_mod.heading_at(pts, mask, t) for t in range(T)], dtype=np.float32)
        return pts, mask, heading
    planned = traj_mod.render_path(
        tr.segments, frames=T, fps=FPS, speed=tr.speed, start=tr.start, heading=tr.heading, height=tr.height
    )
    pts = planned.points
    if tr.follow_keyframe_heights and spec.keyframes:
        pts = traj_mod.apply_keyframe_heights(pts, planned.mask, {k.frame: float(k.pose[0][1]) for k in spec.keyframes}, fps=FPS)
    return pts, planned.mask, planned.heading


def _label(i: int, kf: Keyframe) -> str:
    src = f", {kf.source}" if kf.source else ""
    return f"keyframe {i + 1} (frame {kf.frame}{src})"


def _check(spec: MotionSpec) -> tuple[list[str], list[str]]:
    """(errors, warnings) of a structurally valid spec."""
    errors: list[str] = []
    warnings: list[str] = []
    T = spec.length
    target = target_bone_lengths()
    names = HUMANML3D.joint_names

    seen: dict[int, int] = {}
    for i, kf in enumerate(spec.keyframes):
        if kf.frame >= T:
            errors.append(
                f"{_label(i, kf)}: frame {kf.frame} is outside the motion, which has {T} frames (0–{T - 1}); "
                f"move the keyframe or raise the length (at most {MAX_FRAMES})"
            )
        if kf.frame in seen:
            errors.append(f"{_label(i, kf)}: keyframe {seen[kf.frame] + 1} is already at frame {kf.frame}; give each its own frame")
        seen[kf.frame] = i
        pose = kf.array().astype(np.float64)
        lengths = bone_lengths(pose)
        ratio = np.median(lengths[1:] / target[1:])
        if not (1 - BONE_TOLERANCE <= ratio <= 1 + BONE_TOLERANCE):
            hint = " (millimetres? poses are in metres)" if ratio > 100 else ""
            errors.append(
                f"{_label(i, kf)}: its bones are {ratio:.3g}× the HumanML3D skeleton's{hint}; "
                "give poses in metres on the HumanML3D skeleton (ikmo plan rescales estimated poses)"
            )
            continue
        # Rigs differ in the short bones (a Bandai take's shoulder bone is 40 % of HumanML3D's,
        # its neck half) and people in their proportions (CMU's limbs are up to 34 % off the
        # pose's own scale); a pose in another joint order puts limbs between unrelated joints.
        dev = np.zeros(len(lengths) - 1)
        dev[LIMB_BONES - 1] = np.abs(lengths[LIMB_BONES] / (target[LIMB_BONES] * ratio) - 1)
        if dev.max() > LIMB_TOLERANCE:
            j = int(np.argmax(dev)) + 1
            errors.append(
                f"{_label(i, kf)}: bone to {names[j]} is {lengths[j]:.3f} m, the skeleton's is {target[j]:.3f} m; "
                "is the joint order HumanML3D's?"
            )
        low = float(pose[:, 1].min())
        if low < -0.05:
            errors.append(
                f"{_label(i, kf)}: its lowest joint is {-low:.2f} m below the floor; y values are heights above the floor "
                "(feet at y ≈ 0). Is the pose upside down or centred on the pelvis?"
            )
        elif low > 1.2:
            errors.append(f"{_label(i, kf)}: the whole body floats {low:.2f} m above the floor; y values are absolute heights")
        if kf.guessed_joints:
            warnings.append(f"{_label(i, kf)}: the estimator guessed {', '.join(kf.guessed_joints)} (not visible in the image; not enforced)")

    # Keyframes closer than their pose change allows.
    ordered = sorted((kf for kf in spec.keyframes if kf.frame < T), key=lambda k: k.frame)
    for a, b in itertools.pairwise(ordered):
        dt = (b.frame - a.frame) / FPS
        if dt <= 0:
            continue
        pa, pb = a.array().astype(np.float64), b.array().astype(np.float64)
        la, lb = pa - pa[0], pb - pb[0]
        # Relative to the pelvis, with facing removed: turning on the spot is not a limb movement.
        la = _unturn(la, pa)
        lb = _unturn(lb, pb)
        move = np.linalg.norm(lb - la, axis=-1)
        j = int(np.argmax(move))
        need = max(move[j] / MAX_LIMB_SPEED, abs(pb[0, 1] - pa[0, 1]) / MAX_VERTICAL_SPEED)
        if dt < need:
            gap = int(np.ceil(need * FPS))
            errors.append(
                f"keyframes at frames {a.frame} and {b.frame} are {dt:.2f} s apart, but the {names[j]} moves {move[j]:.2f} m "
                f"between them ({move[j] / dt:.1f} m/s; a person manages about {MAX_LIMB_SPEED:g} m/s): "
                f"put them at least {gap} frames apart"
            )

    _check_paths(spec, errors, warnings)
    _check_facing(spec, errors)
    last = 0
    for i, seg in enumerate(sorted(spec.texts, key=lambda g: g.start)):
        if seg.stop > T:
            errors.append(f"texts[{i}] ({seg.text!r}): frames {seg.start}:{seg.stop} run past the motion's {T} frames")
        if seg.start < last:
            errors.append(f"texts[{i}] ({seg.text!r}): starts at frame {seg.start}, inside the segment before (until {last})")
        last = max(last, seg.stop)

    tr = spec.trajectory
    if isinstance(tr, (DenseTrajectory, GroundTrajectory)) and len(tr.points) != T:
        errors.append(f"trajectory.points has {len(tr.points)} entries but the motion has {T} frames; give one point (or null) per frame")
        return errors, warnings
    try:
        pts, mask, heading = _trajectory_arrays(spec) if tr is not None else (None, None, None)
    except SpecError as e:
        errors.append(f"trajectory: {e}")
        return errors, warnings
    if pts is not None and mask is not None and heading is not None:
        idx = np.flatnonzero(mask)
        y = pts[idx, 1].astype(np.float64)
        if len(idx) and (y.min() < MIN_PELVIS_HEIGHT or y.max() > MAX_PELVIS_HEIGHT):
            k = int(idx[np.argmin(y)] if y.min() < MIN_PELVIS_HEIGHT else idx[np.argmax(y)])
            errors.append(
                f"trajectory: pelvis height {pts[k, 1]:.2f} m at frame {k} is outside {MIN_PELVIS_HEIGHT}–{MAX_PELVIS_HEIGHT} m; "
                "y is the pelvis height above the floor in metres (HumanML3D is Y-up; a standing pelvis is ~0.95 m)"
            )
        if len(idx) > 1:
            dt = np.diff(idx) / FPS
            d = np.diff(pts[idx].astype(np.float64), axis=0)
            horiz = np.hypot(d[:, 0], d[:, 2]) / dt
            vert = np.abs(d[:, 1]) / dt
            k = int(np.argmax(horiz))
            if horiz[k] > MAX_PELVIS_SPEED:
                errors.append(
                    f"trajectory: the pelvis moves {horiz[k]:.1f} m/s between frames {idx[k]} and {idx[k + 1]}, "
                    f"faster than a person can run (~{MAX_PELVIS_SPEED:g} m/s); slow the path down or lengthen the motion"
                )
            elif horiz[k] > WARN_PELVIS_SPEED:
                warnings.append(f"trajectory: {horiz[k]:.1f} m/s near frame {idx[k]} is faster than nearly all training motions")
            k = int(np.argmax(vert))
            if vert[k] > MAX_VERTICAL_SPEED:
                errors.append(
                    f"trajectory: the pelvis rises or drops {vert[k]:.1f} m/s between frames {idx[k]} and {idx[k + 1]} "
                    f"(a person manages about {MAX_VERTICAL_SPEED:g} m/s)"
                )
        if mask[0] and np.hypot(pts[0, 0], pts[0, 2]) > START_TOLERANCE:
            warnings.append(
                f"trajectory: the point at frame 0 is {np.hypot(pts[0, 0], pts[0, 2]):.2f} m from the origin, where every "
                "motion starts (HumanML3D's frame); the pelvis cannot meet it: move the path (and keyframes) to start there"
            )
        for i, kf in enumerate(spec.keyframes):
            if kf.frame < T and mask[kf.frame]:
                dy = abs(float(pts[kf.frame, 1]) - kf.pose[0][1])
                if dy > MAX_HEIGHT_MISMATCH:
                    errors.append(
                        f"{_label(i, kf)}: its pelvis is at {kf.pose[0][1]:.2f} m but the trajectory puts the pelvis at "
                        f"{pts[kf.frame, 1]:.2f} m in that frame; make the trajectory's height follow the keyframe "
                        "(segment trajectories do this with follow_keyframe_heights)"
                    )
                moving = mask[max(kf.frame - 1, 0)] and mask[min(kf.frame + 1, T - 1)]
                step = np.hypot(*(pts[min(kf.frame + 1, T - 1), [0, 2]] - pts[max(kf.frame - 1, 0), [0, 2]]))
                if moving and step > 0.02:
                    diff = np.degrees(np.angle(np.exp(1j * (facing_yaw(kf.array().astype(np.float64)) - heading[kf.frame]))))
                    if abs(diff) > 100:
                        warnings.append(f"{_label(i, kf)}: faces {abs(diff):.0f}° away from the direction of travel (walking backwards?)")
    return errors, warnings


def _check_facing(spec: MotionSpec, errors: list[str]) -> None:
    """Facing targets: frames inside the motion, one heading per frame."""
    seen: set[int] = set()
    for i, f in enumerate(spec.facing):
        if f.frame >= spec.length:
            errors.append(f"facing {i + 1}: frame {f.frame} is outside the motion, which has {spec.length} frames (0–{spec.length - 1})")
        if f.frame in seen:
            errors.append(f"facing {i + 1}: frame {f.frame} already has a heading; give each frame one")
        seen.add(f.frame)


def _check_paths(spec: MotionSpec, errors: list[str], warnings: list[str]) -> None:
    """Joint paths: frames inside the motion, one target per joint and frame, heights above the
    floor (world) and reach from the pelvis (body), speeds a person manages."""
    T = spec.length
    for field, paths in (("joint_paths", spec.joint_paths), ("body_paths", spec.body_paths)):
        owner: dict[tuple[str, int], int] = {}
        for i, path in enumerate(paths):
            where = f"{field}[{i}] ({path.joint}{', ' + path.source if path.source else ''})"
            outside = [f for f in path.frames if f >= T]
            if outside:
                errors.append(f"{where}: frame {outside[0]} is outside the motion, which has {T} frames (0–{T - 1})")
                continue
            if field == "body_paths" and path.joint == "pelvis":
                errors.append(f"{where}: the pelvis cannot have a body-relative path (the body frame is the pelvis's); "
                              "give its path as the trajectory")  # fmt: skip
            for f in path.frames:
                if (path.joint, f) in owner:
                    errors.append(f"{where}: {field}[{owner[path.joint, f]}] already sets {path.joint} at frame {f}")
                    break
                owner[path.joint, f] = i
            pts = path.array().astype(np.float64)
            if field == "joint_paths":
                low = int(np.argmin(pts[:, 1]))
                if pts[low, 1] < -0.05:
                    errors.append(f"{where}: the target at frame {path.frames[low]} is {-pts[low, 1]:.2f} m below the floor; "
                                  "y is the height above the floor in metres")  # fmt: skip
            else:
                far = int(np.argmax(np.linalg.norm(pts, axis=-1)))
                if np.linalg.norm(pts[far]) > MAX_BODY_REACH:
                    errors.append(f"{where}: the target at frame {path.frames[far]} is {np.linalg.norm(pts[far]):.2f} m from "
                                  f"the pelvis; no joint reaches further than about {MAX_BODY_REACH:g} m (metres, not cm?)")  # fmt: skip
            order = np.argsort(path.frames)
            frames, pts = np.asarray(path.frames)[order], pts[order]
            if len(frames) > 1:
                speed = np.linalg.norm(np.diff(pts, axis=0), axis=-1) / (np.diff(frames) / FPS)
                k = int(np.argmax(speed))
                if speed[k] > MAX_JOINT_SPEED:
                    errors.append(f"{where}: the joint moves {speed[k]:.1f} m/s between frames {frames[k]} and {frames[k + 1]}; "
                                  f"a person manages about {MAX_JOINT_SPEED:g} m/s")  # fmt: skip


def _unturn(local: np.ndarray, pose: np.ndarray) -> np.ndarray:
    from ikmo.agents.geometry import rot_y

    return local @ rot_y(-facing_yaw(pose)).T


def format_validation_error(e: ValidationError) -> str:
    """One line per problem: where (dotted path) and what."""
    lines = []
    for err in e.errors():
        loc = ".".join(f"[{x}]" if isinstance(x, int) else str(x) for x in err["loc"]).replace(".[", "[")
        msg = err["msg"].removeprefix("Value error, ")
        lines.append(f"  {loc or 'spec'}: {msg}")
    return "\n".join(lines)
