"""Trajectory Planning Agent: parametric path segments, composed and timed into a pelvis path.

A path is a list of segments drawn "turtle style": each one starts where the previous one
ended, along the heading it ended with, so joins are continuous in position and heading by
construction. Segment shapes (all lengths in metres, angles in degrees):

* ``line``      straight ahead, ``length``.
* ``arc``       ``radius``, ``angle``, turning ``direction`` left or right.
* ``circle``    a full circle (``turns`` of them) of ``radius``, starting tangent to the heading.
* ``s_curve``   one S-shaped weave ``length`` ahead and ``width`` wide (peak to peak), leaving along
                the heading it came in with (zero heading *and* curvature at both ends).
* ``polyline``  through points given relative to the segment's start (X to its left, Z ahead);
                every corner, and the turn toward the first point, is rounded by ``corner_radius``.
* ``hold``      stand still for ``duration`` seconds (or, without one, for the rest of the motion).

Timing: the pelvis moves at constant speed along each moving segment (time parameterised by
arc length). A segment's speed comes from its own ``speed`` or ``duration``; otherwise from the
path's speed; otherwise the untimed segments share one speed that makes the path fill the
motion (when that is a walking pace), or walk at :data:`WALK_SPEED`. Frames after the path
ends are left uncontrolled (mask ``False``). The pelvis height is the skeleton's standing
pelvis height unless given.

World frame: HumanML3D (metres, Y up); by default the path starts at the origin heading +Z,
like the training motions. A left turn turns toward +X (the body's left; counter-clockwise
seen from above).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, TypeAdapter, ValidationError

from ikmo.agents.geometry import heading_direction, standing_pelvis_height
from ikmo.errors import SpecError

WALK_SPEED = 1.2  # m/s, an ordinary walking pace
MIN_FITTED_SPEED = 0.6  # below this a path stretched over the motion looks like slow motion
MAX_FITTED_SPEED = 2.5  # above this a fitted path would need running: say so instead
Direction = Literal["left", "right"]


class _Segment(BaseModel):
    model_config = ConfigDict(extra="forbid")

    speed: PositiveFloat | None = Field(None, description="metres per second along this segment")
    duration: PositiveFloat | None = Field(None, description="seconds this segment takes")

    def pieces(self) -> list[_Piece]:  # pragma: no cover - every subclass overrides
        raise NotImplementedError

    @property
    def length(self) -> float:
        return sum(p.length for p in self.pieces())


class Line(_Segment):
    type: Literal["line"] = "line"
    length_m: PositiveFloat = Field(..., alias="length", description="metres straight ahead")

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    def pieces(self) -> list[_Piece]:
        return [_LinePiece(self.length_m)]


class Arc(_Segment):
    type: Literal["arc"] = "arc"
    radius: PositiveFloat = Field(..., description="metres")
    angle: float = Field(..., gt=0, le=3600, description="degrees turned")
    direction: Direction = "left"

    def pieces(self) -> list[_Piece]:
        sign = 1.0 if self.direction == "left" else -1.0
        return [_ArcPiece(self.radius, sign * math.radians(self.angle))]


class Circle(_Segment):
    type: Literal["circle"] = "circle"
    radius: PositiveFloat = Field(..., description="metres")
    direction: Direction = "left"
    turns: float = Field(1.0, gt=0, le=10, description="how many times round")

    def pieces(self) -> list[_Piece]:
        sign = 1.0 if self.direction == "left" else -1.0
        return [_ArcPiece(self.radius, sign * 2 * math.pi * self.turns)]


class SCurve(_Segment):
    type: Literal["s_curve"] = "s_curve"
    length_m: PositiveFloat = Field(..., alias="length", description="metres from start to end, along the heading")
    width: PositiveFloat | None = Field(None, description="peak-to-peak sideways extent in metres (default length/2)")
    direction: Direction = Field("left", description="side of the first bend")

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    def pieces(self) -> list[_Piece]:
        width = self.width if self.width is not None else self.length_m / 2
        return [_SCurvePiece(self.length_m, width, 1.0 if self.direction == "left" else -1.0)]


class Polyline(_Segment):
    type: Literal["polyline"] = "polyline"
    points: list[tuple[float, float]] = Field(
        ..., min_length=1, description="(x, z) metres relative to the segment's start: x to its left, z ahead"
    )
    corner_radius: float = Field(0.5, ge=0, description="metres; rounds every corner so the heading stays continuous")

    def pieces(self) -> list[_Piece]:
        # Walk point to point: turn toward the next point on an arc, then go straight.
        out: list[_Piece] = []
        x = z = 0.0
        yaw = 0.0
        for k, (px, pz) in enumerate(self.points):
            dx, dz = px - x, pz - z
            if math.hypot(dx, dz) < 1e-9:
                raise SpecError(f"polyline point {k + 1} ({px}, {pz}) repeats the previous point")
            # Target in the local frame: u to the left, v ahead.
            c, s = math.cos(yaw), math.sin(yaw)
            u = c * dx - s * dz  # along the left direction (cos ψ, −sin ψ)
            v = s * dx + c * dz  # along the heading (sin ψ, cos ψ)
            turn = math.atan2(u, v)
            r = self.corner_radius
            if abs(turn) > 1e-9 and r > 0:
                if abs(u) > 1e-12:
                    r = min(r, (u * u + v * v) / (2 * abs(u)))  # the point must lie outside the turning circle
                sign = 1.0 if u >= 0 else -1.0
                theta = _tangent_turn(u * sign, v, r)
                out.append(_ArcPiece(r, sign * theta))
                au, av = _arc_end(r, sign * theta)
                x, z = x + c * au + s * av, z - s * au + c * av
                yaw += sign * theta
                straight = math.hypot(px - x, pz - z)
            else:
                if abs(turn) > 1e-9:
                    raise SpecError("polyline: corner_radius=0 would need turning on the spot; give corner_radius > 0")
                straight = math.hypot(dx, dz)
            if straight > 1e-9:
                out.append(_LinePiece(straight))
                x, z = px, pz
        return out


class Hold(_Segment):
    type: Literal["hold"] = "hold"

    def pieces(self) -> list[_Piece]:
        return []


Segment = Annotated[Line | Arc | Circle | SCurve | Polyline | Hold, Field(discriminator="type")]
SEGMENT_ADAPTER: TypeAdapter[list[Segment]] = TypeAdapter(list[Segment])


def _tangent_turn(u: float, v: float, r: float) -> float:
    """Left turn (radians) on a circle of radius ``r`` after which the heading points at (u, v).

    The turning centre is C = (r, 0); after turning θ the walker is at C + r·(−cos θ, sin θ)
    heading (sin θ, cos θ), so in complex form Q − C = e^{−iθ}(−r + iλ) with λ = √(|Q−C|² − r²).
    """
    du, dv = u - r, v
    lam = math.sqrt(max(du * du + dv * dv - r * r, 0.0))
    return (math.atan2(lam, -r) - math.atan2(dv, du)) % (2 * math.pi)


def _arc_end(r: float, angle: float) -> tuple[float, float]:
    """Local (u, v) end point of an arc turning ``angle`` (signed, + left) on radius ``r``."""
    sign = 1.0 if angle >= 0 else -1.0
    a = abs(angle)
    return sign * r * (1 - math.cos(a)), r * math.sin(a)


# --- pieces: the primitive shapes segments are made of -------------------------------------


@dataclass(frozen=True)
class _State:
    x: float
    z: float
    yaw: float

    def to_world(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local (u left, v ahead) offsets → world x, z."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        # ahead = (sin ψ, cos ψ) in (x, z); left = (cos ψ, −sin ψ)
        return self.x + c * u + s * v, self.z - s * u + c * v


class _Piece:
    length: float

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v, turned heading) at arc lengths ``s``."""
        raise NotImplementedError


@dataclass(frozen=True)
class _LinePiece(_Piece):
    length: float

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.zeros_like(s), s, np.zeros_like(s)


@dataclass(frozen=True)
class _ArcPiece(_Piece):
    radius: float
    angle: float  # signed radians, + = left

    @property
    def length(self) -> float:  # type: ignore[override]
        return self.radius * abs(self.angle)

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sign = 1.0 if self.angle >= 0 else -1.0
        a = s / self.radius
        return sign * self.radius * (1 - np.cos(a)), self.radius * np.sin(a), sign * a


@dataclass(frozen=True)
class _SCurvePiece(_Piece):
    """Lateral offset ``w(t) ∝ sin 2πt − ½ sin 4πt`` over forward ``t ∈ [0, 1]``: zero slope and curvature at both ends."""

    forward: float
    width: float
    sign: float
    table: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.linspace(0.0, 1.0, 4001)
        shape = np.sin(2 * np.pi * t) - 0.5 * np.sin(4 * np.pi * t)
        peak = float(np.max(shape))  # 3√3/4, at t = 1/3
        u = self.sign * (self.width / 2) * shape / peak
        v = self.forward * t
        du = np.gradient(u, v)
        seg = np.hypot(np.diff(u), np.diff(v))
        s = np.concatenate([[0.0], np.cumsum(seg)])
        object.__setattr__(self, "table", (s, u, v, np.arctan2(du, 1.0)))

    @property
    def length(self) -> float:  # type: ignore[override]
        return float(self.table[0][-1])

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ts, u, v, h = self.table
        return np.interp(s, ts, u), np.interp(s, ts, v), np.interp(s, ts, h)


# --- timing and rendering ------------------------------------------------------------------


@dataclass
class PlannedPath:
    """A rendered pelvis path: per-frame points, which frames are controlled, and headings."""

    points: np.ndarray  # [T, 3] float32, metres
    mask: np.ndarray  # [T] bool
    heading: np.ndarray  # [T] float32 radians: direction of travel (last one while holding)
    speeds: list[float]  # m/s of each segment (0 for holds)
    durations: list[float]  # seconds of each segment
    segments: list[Segment]
    notes: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return len(self.mask)

    @property
    def end_frame(self) -> int:
        """Last controlled frame + 1."""
        idx = np.flatnonzero(self.mask)
        return int(idx[-1]) + 1 if len(idx) else 0


def time_segments(
    segments: Sequence[Segment], *, frames: int, fps: float = 20.0, speed: float | None = None
) -> tuple[list[float], list[float], list[str]]:
    """Speed and duration of every segment (see the module docstring for the rules)."""
    if frames < 2:
        raise SpecError(f"a trajectory needs at least 2 frames, got {frames}")
    total = (frames - 1) / fps
    notes: list[str] = []
    lengths = [seg.length for seg in segments]
    speeds: list[float | None] = []
    durations: list[float | None] = []
    for seg, length in zip(segments, lengths, strict=True):
        if isinstance(seg, Hold):
            if seg.speed is not None:
                raise SpecError("a hold segment stands still: it takes a duration, not a speed")
            speeds.append(0.0)
            durations.append(seg.duration)
        elif seg.duration is not None:
            if seg.speed is not None and abs(seg.speed * seg.duration - length) > 1e-6 * max(length, 1):
                raise SpecError(
                    f"{seg.type}: speed {seg.speed} m/s × duration {seg.duration} s does not match its length {length:.2f} m; give one of them"
                )
            speeds.append(length / seg.duration)
            durations.append(seg.duration)
        elif seg.speed is not None or speed is not None:
            v = seg.speed if seg.speed is not None else speed
            assert v is not None
            speeds.append(v)
            durations.append(length / v)
        else:
            speeds.append(None)
            durations.append(None)
    fixed = sum(d for d in durations if d is not None)
    untimed = [i for i, (s, d) in enumerate(zip(speeds, durations, strict=True)) if s is None and d is None]
    fills = [i for i, seg in enumerate(segments) if isinstance(seg, Hold) and seg.duration is None]
    if len(fills) > 1:
        raise SpecError("only one hold segment may leave its duration open (it fills the rest of the motion)")
    if untimed:
        untimed_length = sum(lengths[i] for i in untimed)
        room = total - fixed - (1.0 if fills else 0.0)
        fitted = untimed_length / room if room > 0 else math.inf
        if fills or fitted < MIN_FITTED_SPEED:
            v = max(WALK_SPEED, fitted) if room > 0 else math.inf
        else:
            v = fitted
        if not math.isfinite(v) or v > MAX_FITTED_SPEED:
            raise SpecError(
                f"the path is {untimed_length:.1f} m long but only {max(room, 0):.1f} s are left for it in a "
                f"{frames}-frame motion: that needs {untimed_length / max(room, 1e-9):.1f} m/s. Give a speed "
                f"(e.g. speed=3 to run), a shorter path or a longer motion (at most 1200 frames)"
            )
        if v > 1.8:
            notes.append(f"the path needs {v:.2f} m/s to fit the motion: that is faster than walking")
        for i in untimed:
            speeds[i] = v
            durations[i] = lengths[i] / v
    used = sum(d for d in durations if d is not None)
    if fills:
        left = total - used
        if left < 0:
            raise SpecError(f"the path takes {used:.1f} s, longer than the {total:.2f} s motion; no time is left to stand")
        durations[fills[0]] = left
    used = sum(d for d in durations if d is not None)
    if used > total + 1e-6:
        raise SpecError(
            f"the path takes {used:.1f} s but the motion lasts {total:.2f} s ({frames} frames at {fps:g} fps): "
            f"raise the speed, shorten the path or lengthen the motion (at most 1200 frames)"
        )
    return [float(s) for s in speeds], [float(d) for d in durations], notes  # type: ignore[arg-type]


def path_frames(segments: Sequence[Segment], *, frames: int, fps: float = 20.0, speed: float | None = None) -> int | None:
    """Frames a path takes at its own pace when it would end early in a ``frames``-frame
    motion (a 3 m line walked at 1.2 m/s ends after 2.5 s of 9.8), so a motion whose length
    nobody gave can end with it; ``None`` when the path fills the motion (an open hold, or
    segments stretched to its length)."""
    if any(isinstance(seg, Hold) and seg.duration is None for seg in segments):
        return None
    try:
        _, durations, _ = time_segments(segments, frames=frames, fps=fps, speed=speed)
    except SpecError:
        return None  # it does not fit: the caller's length is reported by the planner as it was
    used = round(sum(durations) * fps) + 1
    return used if used < frames else None


def render_path(
    segments: Sequence[Segment],
    *,
    frames: int,
    fps: float = 20.0,
    speed: float | None = None,
    start: tuple[float, float] = (0.0, 0.0),
    heading: float = 0.0,
    height: float | None = None,
) -> PlannedPath:
    """Sample a segment path at every frame: constant speed along each segment.

    ``start`` is the (x, z) start point, ``heading`` the start heading in degrees (0 = +Z, 90 = +X).
    """
    if not segments:
        raise SpecError("a trajectory needs at least one segment")
    speeds, durations, notes = time_segments(segments, frames=frames, fps=fps, speed=speed)
    h = standing_pelvis_height() if height is None else float(height)
    t = np.arange(frames) / fps
    points = np.zeros((frames, 3))
    points[:, 1] = h
    mask = np.zeros(frames, dtype=bool)
    yaw_out = np.zeros(frames)
    state = _State(start[0], start[1], math.radians(heading))
    t0 = 0.0
    # Each frame belongs to the last segment that starts at or before it.
    for seg, v, dur in zip(segments, speeds, durations, strict=True):
        t1 = t0 + dur
        sel = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
        pieces = seg.pieces()
        if not pieces:  # hold
            points[sel, 0], points[sel, 2] = state.x, state.z
            yaw_out[sel] = state.yaw
        else:
            s_frames = (t[sel] - t0) * v
            state = _render_pieces(pieces, state, s_frames, points, yaw_out, np.flatnonzero(sel))
        mask |= sel
        t0 = t1
    # Frames after the path are uncontrolled; keep the end point there so plots stay sane.
    end = int(np.flatnonzero(mask)[-1]) + 1
    points[end:, [0, 2]] = points[end - 1, [0, 2]]
    yaw_out[end:] = yaw_out[end - 1]
    return PlannedPath(
        points=points.astype(np.float32),
        mask=mask,
        heading=yaw_out.astype(np.float32),
        speeds=speeds,
        durations=durations,
        segments=list(segments),
        notes=notes,
    )


def _render_pieces(
    pieces: list[_Piece], state: _State, s: np.ndarray, points: np.ndarray, yaw_out: np.ndarray, idx: np.ndarray
) -> _State:
    """Write the points at arc lengths ``s`` along consecutive pieces; return the end state."""
    offset = 0.0
    for k, piece in enumerate(pieces):
        last = k == len(pieces) - 1
        sel = (s >= offset - 1e-9) & ((s < offset + piece.length) | last)
        if sel.any():
            u, v, turned = piece.local(np.clip(s[sel] - offset, 0.0, piece.length))
            x, z = state.to_world(u, v)
            points[idx[sel], 0] = x
            points[idx[sel], 2] = z
            yaw_out[idx[sel]] = state.yaw + turned
        ue, ve, te = piece.local(np.array([piece.length]))
        xe, ze = state.to_world(ue, ve)
        state = _State(float(xe[0]), float(ze[0]), state.yaw + float(te[0]))
        offset += piece.length
    return state


def end_state(segments: Sequence[Segment], start: tuple[float, float] = (0.0, 0.0), heading: float = 0.0) -> tuple[float, float, float]:
    """(x, z, heading in degrees) where a path ends; exact, independent of timing."""
    state = _State(start[0], start[1], math.radians(heading))
    for seg in segments:
        for piece in seg.pieces():
            ue, ve, te = piece.local(np.array([piece.length]))
            xe, ze = state.to_world(ue, ve)
            state = _State(float(xe[0]), float(ze[0]), state.yaw + float(te[0]))
    return state.x, state.z, math.degrees(state.yaw)


def heading_at(points: np.ndarray, mask: np.ndarray, frame: int, default: float = 0.0) -> float:
    """Direction of travel (radians) of a dense path at ``frame``, from its neighbours; the last
    moving direction while standing still."""
    xz = points[:, [0, 2]].astype(np.float64)
    n = len(xz)
    for radius in range(1, n):
        lo, hi = max(frame - radius, 0), min(frame + radius, n - 1)
        if not (mask[lo] and mask[hi]):
            continue
        d = xz[hi] - xz[lo]
        if np.hypot(*d) > 1e-3:
            return float(np.arctan2(d[0], d[1]))
    return default


def apply_keyframe_heights(
    points: np.ndarray, mask: np.ndarray, heights: dict[int, float], *, fps: float = 20.0
) -> np.ndarray:
    """Let the pelvis height follow keyframes: around each keyframe frame the path's y eases
    (raised cosine) to that keyframe's pelvis height, over the time lowering or raising the
    body needs (0.5 s plus 1 s per metre of change)."""
    out = points.astype(np.float64).copy()
    t = np.arange(len(out))
    for frame, h in sorted(heights.items()):
        if not (0 <= frame < len(out)) or not mask[frame]:
            continue
        delta = abs(h - out[frame, 1])
        half = max(round((0.5 + min(delta, 1.0)) * fps), 1)  # at most 1.5 s either side
        w = np.clip(1 - np.abs(t - frame) / half, 0, 1)
        w = 0.5 - 0.5 * np.cos(np.pi * w)
        out[:, 1] += w * (h - out[:, 1])
    return out.astype(np.float32)


# --- the inline grammar --------------------------------------------------------------------

_KIND_ALIASES = {
    "line": "line",
    "straight": "line",
    "forward": "line",
    "arc": "arc",
    "turn": "arc",
    "circle": "circle",
    "s-curve": "s_curve",
    "s_curve": "s_curve",
    "scurve": "s_curve",
    "s": "s_curve",
    "polyline": "polyline",
    "path": "polyline",
    "hold": "hold",
    "stand": "hold",
    "wait": "hold",
}
_KEY_ALIASES = {"dir": "direction", "r": "radius", "len": "length", "l": "length", "w": "width", "corner": "corner_radius"}
_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")


def parse_segments(text: str, *, fps: float = 20.0) -> list[Segment]:
    """Parse the inline path grammar into segments (see :func:`parse_inline`)."""
    if not text or not text.strip():
        raise SpecError("empty trajectory spec; try e.g. 'circle:radius=2' or 'line:length=3;hold'")
    raw: list[dict[str, object]] = []
    for part in re.split(r"[;]|\s+then\s+|\s*>\s*", text.strip()):
        part = part.strip()
        if not part:
            continue
        kind_text, _, params_text = part.partition(":")
        kind = _KIND_ALIASES.get(kind_text.strip().lower())
        if kind is None:
            raise SpecError(
                f"trajectory segment {kind_text.strip()!r}: unknown kind; expected one of line, arc, circle, s-curve, polyline, hold"
            )
        seg: dict[str, object] = {"type": kind}
        then: list[str] = []
        for item in filter(None, (p.strip() for p in params_text.split(","))):
            key, eq, value = item.partition("=")
            key = _KEY_ALIASES.get(key.strip().lower(), key.strip().lower())
            value = value.strip()
            if not eq:
                if key in ("left", "right", "cw", "ccw", "clockwise", "counterclockwise"):
                    key, value = "direction", key
                else:
                    raise SpecError(f"trajectory segment {part!r}: expected key=value, got {item!r}")
            if key == "then":
                then.append(value)
            elif key == "direction":
                seg[key] = _direction(value, part)
            elif key == "points":
                seg[key] = _points(value, part)
            elif key == "frames":
                seg["duration"] = _number(value, key, part) / fps
            else:
                seg[key] = _number(value, key, part)
        raw.append(seg)
        for kind_then in then:
            kind2 = _KIND_ALIASES.get(kind_then.lower())
            if kind2 is None:
                raise SpecError(f"trajectory segment {part!r}: then={kind_then!r} is not a segment kind")
            raw.append({"type": kind2})
    try:
        return SEGMENT_ADAPTER.validate_python(raw)
    except ValidationError as e:
        raise SpecError(f"trajectory {text!r}: {_explain(e, raw)}") from None


def parse_inline(
    text: str,
    *,
    frames: int,
    fps: float = 20.0,
    speed: float | None = None,
    start: tuple[float, float] = (0.0, 0.0),
    heading: float = 0.0,
    height: float | None = None,
) -> PlannedPath:
    """Plan a pelvis path from an inline spec such as ``circle:radius=2``.

    Grammar::

        path    := segment ( (";" | " then " | ">") segment )*
        segment := kind [ ":" param ( "," param )* ]
        kind    := line | arc | circle | s-curve | polyline | hold   (aliases: straight, turn,
                   scurve, s, path, stand, wait)
        param   := key "=" value | left | right | cw | ccw

    Keys: ``length``, ``radius``, ``angle`` (degrees), ``width``, ``turns``, ``direction``
    (left/right/cw/ccw), ``points`` (``X/Z|X/Z|...`` metres, X to the segment start's left, Z
    ahead), ``corner_radius``, ``speed`` (m/s), ``duration`` (s), ``frames`` (a duration in
    frames) and ``then=KIND`` (append a default segment, e.g. ``then=hold``: stand for the rest).

    Examples: ``circle:radius=2``; ``line:length=3,speed=1.5;hold:duration=2``;
    ``s-curve:length=4,then=hold``; ``arc:radius=1.5,angle=90,right > line:length=2``;
    ``polyline:points=0/2|2/2|2/0``.

    Returns the dense path ``[frames, 3]`` (metres, HumanML3D world) with its mask.
    """
    segments = parse_segments(text, fps=fps)
    return render_path(segments, frames=frames, fps=fps, speed=speed, start=start, heading=heading, height=height)


def _number(value: str, key: str, part: str) -> float:
    v = value.lower().removesuffix("m/s").removesuffix("deg").removesuffix("s").removesuffix("m").strip()
    if not _NUMBER.match(v):
        raise SpecError(f"trajectory segment {part!r}: {key}={value!r} is not a number")
    return float(v)


def _direction(value: str, part: str) -> str:
    v = value.lower()
    if v in ("left", "ccw", "counterclockwise", "anticlockwise"):
        return "left"
    if v in ("right", "cw", "clockwise"):
        return "right"
    raise SpecError(f"trajectory segment {part!r}: direction={value!r}; expected left, right, cw or ccw")


def _points(value: str, part: str) -> list[tuple[float, float]]:
    out = []
    for p in value.split("|"):
        xs, slash, zs = p.partition("/")
        if not slash:
            raise SpecError(f"trajectory segment {part!r}: point {p!r} should be X/Z (e.g. 0/2|2/2)")
        out.append((_number(xs, "points", part), _number(zs, "points", part)))
    return out


def _explain(e: ValidationError, raw: list[dict[str, object]]) -> str:
    msgs = []
    for err in e.errors():
        loc = err["loc"]
        where = ""
        if loc and isinstance(loc[0], int):
            seg = raw[loc[0]]
            where = f"segment {loc[0] + 1} ({seg.get('type')})"
            rest = [str(x) for x in loc[2:]] if len(loc) > 2 else []
            if rest:
                where += " " + ".".join(rest)
        msgs.append(f"{where}: {err['msg']}")
    return "; ".join(msgs)


def direction_vector(yaw: float) -> np.ndarray:
    """Alias of :func:`ikmo.agents.geometry.heading_direction`, for callers of this module."""
    return heading_direction(yaw)
