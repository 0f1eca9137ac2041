"""From a request to a MotionSpec: the draft every backend produces, the offline rule-based
planner, and the composer that turns a draft plus keyframe sources into a validated spec.

A :class:`PlanDraft` is what a planner decides: the prompt, the length, the path (as the
MotionSpec's own :class:`~ikmo.spec.SegmentTrajectory`), which poses happen when, and the
questions still open. Poses themselves never come from a language model: they come from images,
pose files or the pose library, so :func:`compose_spec` loads them, places them in time, turns
them along the path and captions them.

The rule-based planner (:func:`parse_request`) is deterministic and covers the common requests:
paths ("walk in a circle of radius 2 m", "an S-curve 4 m long, then stand", "3 m forward then
turn left", "a square of 2 m"), speeds ("at 1.5 m/s", "slowly", "run"), lengths ("for 6
seconds", "120 frames") and timed actions ("kick at frame 100", "squat at 3 s").
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ikmo import __version__ as _ikmo_version
from ikmo.agents import trajectory as traj_mod
from ikmo.agents.captions import describe_pose
from ikmo.agents.estimators import PoseEstimate, PoseEstimator
from ikmo.agents.geometry import neutral_pose
from ikmo.agents.keyframes import KeyframeRequest, load_pose_estimate, orient_pose, place_frames
from ikmo.errors import SpecError
from ikmo.spec import (
    FPS,
    MAX_FRAMES,
    MAX_LENGTH,
    Keyframe,
    MotionSpec,
    Provenance,
    SegmentTrajectory,
    format_validation_error,
)

DEFAULT_RADIUS = 1.5
DEFAULT_LINE = 3.0
DEFAULT_S_LENGTH = 4.0

# --- the draft ---------------------------------------------------------------------------------


class DraftKeyframe(BaseModel):
    """A pose to hit: one of the user's keyframe sources, or a library pose (``pose:NAME``)."""

    model_config = ConfigDict(extra="forbid")

    source: str = Field(..., description="a keyframe source the user gave, or pose:NAME (stand, squat, kick-right, ...)")
    frame: int | None = Field(None, ge=0, description="frame (20 fps); null = place automatically")
    description: str | None = None


class PlanDraft(BaseModel):
    """What a planner decided; :func:`compose_spec` turns it into a MotionSpec."""

    model_config = ConfigDict(extra="forbid", title="IKMo plan draft")

    prompt: str = Field(..., min_length=1, description="the motion in words, like a HumanML3D caption")
    length: int = Field(MAX_FRAMES, ge=2, le=MAX_LENGTH, description="frames at 20 fps")
    trajectory: SegmentTrajectory | None = Field(None, description="the pelvis path; null = not controlled")
    keyframes: list[DraftKeyframe] = Field(default_factory=list)
    questions: list[str] = Field(default_factory=list, description="what to ask the user before the plan is complete")
    notes: list[str] = Field(default_factory=list, description="assumptions made")


# --- rule-based parsing ------------------------------------------------------------------------

_NUM = r"(\d+(?:\.\d+)?)"
_LEN_UNIT = r"(m|meters?|metres?|cm|centimet(?:er|re)s?|ft|feet|foot)\b"
_WORD_NUMBERS = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8, "nine": 9, "ten": 10, "a half": 0.5, "half a": 0.5}
_SPEED_WORDS = [
    (r"\bsprint", 5.0), (r"\b(run|runs|running|ran)\b", 3.0), (r"\bjog", 2.2), (r"\b(quickly|fast|briskly|hurr)", 1.7),
    (r"\b(slowly|slow|stroll|leisurely|carefully)", 0.8),
]  # fmt: skip
_ACTIONS = [
    (r"side[- ]?kick", "side-kick"), (r"\bkick", "kick"), (r"\bsquat|\bcrouch", "squat"), (r"\blunge", "lunge"),
    (r"knee (raise|up)|raises? (the |a |his |her |their )?(left |right )?knee", "knee-raise"),
    (r"(raises?|lifts?|puts? up|throws? up) (both |the |his |her |their )?(arms|hands)|arms? up|hands? up", "arms-up"),
    (r"t[- ]?pose|arms (out|wide|stretched)", "t-pose"), (r"\bbow", "bow"),
]  # fmt: skip


@dataclass
class Event:
    """An action the user timed ("kick at frame 100")."""

    phrase: str
    frame: int
    pose: str | None  # library pose name when the action maps to one


@dataclass
class ParsedRequest:
    segments: list[traj_mod.Segment] = field(default_factory=list)
    speed: float | None = None
    length: int | None = None
    events: list[Event] = field(default_factory=list)
    in_place: bool = False
    prompt: str = ""
    notes: list[str] = field(default_factory=list)
    path_notes: list[str] = field(default_factory=list)  # assumptions about the path the words describe

    @property
    def has_path(self) -> bool:
        return bool(self.segments) and any(not isinstance(s, traj_mod.Hold) for s in self.segments)


def _metres(value: str, unit: str) -> float:
    v = float(value)
    unit = unit.lower()
    if unit.startswith("c"):
        return v / 100
    if unit.startswith(("f", "ft")):
        return v * 0.3048
    return v


def _words_to_numbers(text: str) -> str:
    for word, n in _WORD_NUMBERS.items():
        text = re.sub(rf"\b{word}\b(?=\s*(m|meters?|metres?|seconds?|s|times|turns?|circles?|laps?)\b)", str(n), text)
    return text


def _direction(clause: str) -> Literal["left", "right"] | None:
    if re.search(r"counter[- ]?clockwise|anti[- ]?clockwise|\bccw\b|(to|toward|towards|on) the left|\bleft\b", clause):
        return "left"
    if re.search(r"\bclockwise\b|\bcw\b|(to|toward|towards|on) the right|\bright\b", clause):
        return "right"
    return None


def _clause_segment(clause: str, notes: list[str]) -> list[traj_mod.Segment]:
    """The path segment(s) one clause asks for, if any."""
    lengths = [_metres(v, u) for v, u in re.findall(_NUM + r"\s*" + _LEN_UNIT, clause)]
    side = _direction(clause)
    duration = None
    m = re.search(r"\bfor\s+(about\s+)?" + _NUM + r"\s*(s|sec|secs|seconds?)\b(?![- ]*(long|clip|motion|animation|sequence))", clause)
    if m:
        duration = float(m.group(2))
    if re.search(r"\bcircle|circular|\bround\b|\blaps?\b|\bloop", clause):
        r = None
        if m := re.search(r"radius\D{0,12}?" + _NUM + r"\s*" + _LEN_UNIT, clause) or re.search(_NUM + r"\s*" + _LEN_UNIT + r"\s*radius", clause):
            r = _metres(m.group(1), m.group(2))
        elif m := re.search(r"diameter\D{0,12}?" + _NUM + r"\s*" + _LEN_UNIT, clause) or re.search(_NUM + r"\s*" + _LEN_UNIT + r"\s*diameter", clause):
            r = _metres(m.group(1), m.group(2)) / 2
        elif lengths:
            r = lengths[0]
        if r is None:
            r = DEFAULT_RADIUS
            notes.append(f"no radius given for the circle: assumed {DEFAULT_RADIUS} m")
        turns = 1.0
        if m := re.search(_NUM + r"\s*(times|turns|circles|laps)", clause):
            turns = float(m.group(1))
        elif re.search(r"\btwice\b", clause):
            turns = 2.0
        elif re.search(r"\bhalf\b", clause):
            turns = 0.5
        return [traj_mod.Circle(radius=r, direction=side or "left", turns=turns, duration=duration)]
    if re.search(r"s[- ]?(curve|shape|shaped|path|bend)|\bserpentine|\bsnake|\bweav|\bwav(y|ing)", clause):
        length = lengths[0] if lengths else DEFAULT_S_LENGTH
        width = None
        if m := re.search(_NUM + r"\s*" + _LEN_UNIT + r"\s*wide", clause):
            width = _metres(m.group(1), m.group(2))
        if not lengths:
            notes.append(f"no length given for the S-curve: assumed {DEFAULT_S_LENGTH} m")
        return [traj_mod.SCurve(length=length, width=width, direction=side or "left", duration=duration)]
    if re.search(r"zig[- ]?zag", clause):
        length = lengths[0] if lengths else DEFAULT_S_LENGTH
        n = 4
        leg = length / n
        pts = [((0.5 if k % 2 == 0 else -0.5) * leg, leg * (k + 1)) for k in range(n)]
        return [traj_mod.Polyline(points=pts, corner_radius=0.3, duration=duration)]
    if re.search(r"\bsquare\b|\brectangle\b", clause):
        a = lengths[0] if lengths else 2.0
        b = lengths[1] if len(lengths) > 1 else a
        s = 1.0 if (side or "left") == "left" else -1.0
        return [traj_mod.Polyline(points=[(0, b), (s * a, b), (s * a, 0), (0, 0)], corner_radius=0.4, duration=duration)]
    if re.search(r"\bturn(s|ing)?\b|\barc\b|\bcurve", clause):
        angle = 90.0
        if m := re.search(_NUM + r"\s*(°|deg|degrees?)", clause):
            angle = float(m.group(1))
        elif re.search(r"around|u[- ]?turn|back\b", clause):
            angle = 180.0
        radius = 1.0
        if m := re.search(r"radius\D{0,12}?" + _NUM + r"\s*" + _LEN_UNIT, clause):
            radius = _metres(m.group(1), m.group(2))
        out: list[traj_mod.Segment] = [traj_mod.Arc(radius=radius, angle=angle, direction=side or "left")]
        if lengths and not re.search(r"radius", clause):
            out.append(traj_mod.Line(length=lengths[-1]))
        return out
    if re.search(r"\b(stand|stands|standing|stop|stops|stay|stays|wait|waits|pause|rest|remain|hold)\b", clause) and not re.search(
        r"\bwalk|\brun|\bgo\b|\bmove", clause
    ):
        return [traj_mod.Hold(duration=duration)]
    if lengths and re.search(r"\b(walk|walks|run|runs|jog|go|goes|move|moves|step|steps|forward|straight|ahead|line)\b", clause):
        return [traj_mod.Line(length=lengths[0], duration=duration)]
    if re.search(r"\b(straight|forward|ahead|in a line)\b", clause):
        notes.append(f"no distance given for the straight walk: assumed {DEFAULT_LINE} m")
        return [traj_mod.Line(length=DEFAULT_LINE, duration=duration)]
    return []


def _event_pose(phrase: str) -> str | None:
    for pattern, name in _ACTIONS:
        if re.search(pattern, phrase):
            if name in ("kick", "side-kick", "lunge", "knee-raise"):
                side = "left" if re.search(r"\bleft\b", phrase) else "right" if re.search(r"\bright\b", phrase) else None
                base = {"kick": "kick", "side-kick": "side-kick", "lunge": "lunge", "knee-raise": "knee-raise"}[name]
                default = {"kick": "right", "side-kick": "left", "lunge": "left", "knee-raise": "left"}[name]
                return f"{base}-{side or default}"
            return name
    return None


def parse_request(text: str, *, fps: float = FPS) -> ParsedRequest:
    """Read paths, speeds, lengths and timed actions out of the user's words."""
    out = ParsedRequest()
    raw = text.strip()
    low = _words_to_numbers(raw.lower())
    # Speeds.
    if m := re.search(_NUM + r"\s*(m/s|mps|meters? per second|metres? per second)", low):
        out.speed = float(m.group(1))
    elif m := re.search(_NUM + r"\s*(km/h|kmh|kph)", low):
        out.speed = float(m.group(1)) / 3.6
    else:
        for pattern, v in _SPEED_WORDS:
            if re.search(pattern, low):
                out.speed = v
                out.notes.append(f"'{re.search(pattern, low).group(0)}': moving at {v} m/s")  # type: ignore[union-attr]
                break
    # Motion length.
    m = re.search(r"(?<!at )(?<!frame )\b(\d+)\s*frames?\b(?!\s*\d)", low)
    if m and not re.search(r"at\s+frames?\s+" + m.group(1), low):
        out.length = int(m.group(1))
    if m := re.search(r"\b" + _NUM + r"[- ]?(s|sec|secs|seconds?)[- ]?(long|motion|clip|animation|sequence)", low) or re.search(
        r"(motion|clip|animation|sequence)\s+of\s+" + _NUM + r"\s*(s|sec|secs|seconds?)", low
    ):
        value = m.group(1) if m.group(1)[0].isdigit() else m.group(2)
        out.length = round(float(value) * fps)
    # Timed actions: "<action> at frame N" / "at N s".
    for m in re.finditer(r"([a-z' -]*?)\s*\bat\s+(?:frame\s*(\d+)|(\d+(?:\.\d+)?)\s*(?:s|sec|secs|seconds?)\b|second\s+(\d+(?:\.\d+)?))", low):
        phrase = re.split(r",|\bthen\b|\band\b|;", m.group(1))[-1].strip()
        frame = int(m.group(2)) if m.group(2) else round(float(m.group(3) or m.group(4)) * fps)
        out.events.append(Event(phrase=phrase, frame=frame, pose=_event_pose(phrase)))
    # Path clauses, in order.
    clauses = [c.strip() for c in re.split(r",|;|\.\s|\bthen\b|\bafter that\b|\bbefore\b|\band\b", low) if c.strip()]
    for clause in clauses:
        if re.fullmatch(r"[a-z' -]*\bat\s+(frame\s*\d+|\d+(\.\d+)?\s*s\w*)", clause):
            continue  # a timed action, not a path
        out.segments += _clause_segment(clause, out.path_notes)
    out.in_place = bool(re.search(r"in place|on the spot|on the same spot|without moving|stands? still|stay(s)? still|stationary", low))
    if out.in_place:
        out.segments = [s for s in out.segments if isinstance(s, traj_mod.Hold)]
    out.prompt = make_prompt(raw)
    return out


_VERB_3RD = {"go": "goes", "do": "does", "have": "has"}
_VERBS = ["walk", "run", "jog", "sprint", "kick", "squat", "jump", "hop", "turn", "stand", "raise", "wave", "lunge", "bow", "stop", "sit", "dance", "step", "spin", "crouch", "stretch", "move", "punch", "throw", "bend", "lift", "look", "reach", "climb", "crawl", "kneel", "lie", "stay", "wait", "pause", "circle", "go", "do", "strike", "swing", "shake", "clap", "nod", "rest", "pose", "stride", "march", "skip", "leap", "lean", "twist", "rotate"]


def _third_person(verb: str) -> str:
    if verb in _VERB_3RD:
        return _VERB_3RD[verb]
    return verb + ("es" if verb.endswith(("sh", "ch", "x", "z", "ss")) else "s")


def make_prompt(text: str) -> str:
    """The user's words as a HumanML3D-style caption: numbers, units and frame times removed."""
    t = " " + text.strip() + " "
    sub = [
        r"\bat\s+(frame\s*\d+|\d+(\.\d+)?\s*(s|sec|secs|seconds?)\b|second\s+\d+(\.\d+)?)",
        r"\b(for\s+)?(a\s+|an\s+)?\d+(\.\d+)?[- ]?(s|sec|secs|seconds?|frames?)\b([- ]?long)?(\s+(clip|motion|animation|sequence))?",
        r"\b(at|with)\s+(a\s+speed\s+of\s+)?\d+(\.\d+)?\s*(m/s|km/h|kmh|kph|mps|meters? per second|metres? per second)",
        r"\b(of|with)\s+(a\s+)?(radius|diameter|width|side)\s+(of\s+)?\d+(\.\d+)?\s*" + _LEN_UNIT,
        r"\b(of\s+|by\s+)?\d+(\.\d+)?\s*" + _LEN_UNIT + r"(\s+(long|wide|in radius|radius|in diameter|diameter))?",
        r"\b\d+(\.\d+)?\s*(°|deg\b|degrees?\b)",
    ]
    for pattern in sub:
        t = re.sub(pattern, " ", t, flags=re.I)
    t = re.sub(r"\s+([,.;])", r"\1", re.sub(r"\s+", " ", t)).strip(" ,;")
    t = re.sub(r"([,;])(?=[,;])", "", t)
    if not t:
        return ""
    if not re.match(r"(a|the|one)\s+(person|man|woman|human|figure|character|someone)|someone|somebody|he\b|she\b|they\b", t, flags=re.I):
        t = "a person " + t
    # Base-form verbs that start a clause take the third person ("walk ..., then stand" → "walks ..., then stands").
    def conj(m: re.Match[str]) -> str:
        return m.group(1) + _third_person(m.group(2).lower())

    t = re.sub(r"(^a person |, |; |\bthen |\band |\bbefore |\bafter that )(" + "|".join(_VERBS) + r")\b", conj, t, flags=re.I)
    return t[0].lower() + t[1:]


#: The shortest motion a path alone sets (a 1 m line still gets a second to be walked in).
MIN_PATH_FRAMES = 20


def rule_based_draft(text: str, *, keyframes: Sequence[KeyframeRequest] = (), trajectory: str | None = None,
                     length: int | None = None, speed: float | None = None, ask: bool = False) -> PlanDraft:  # fmt: skip
    """The offline planner: a :class:`PlanDraft` from words (and an inline trajectory, if given)."""
    parsed = parse_request(text)
    notes = list(parsed.notes) + ([] if trajectory else parsed.path_notes)  # an inline path replaces the words' one
    segments = traj_mod.parse_segments(trajectory) if trajectory else parsed.segments
    questions = []
    if not text.strip() and not keyframes:
        questions.append("What should the person do? Describe the motion, e.g. 'walk in a circle, then wave'.")
    if ask and not trajectory and not parsed.has_path and not parsed.in_place:
        questions.append(
            "Where should the person go? For example 'walk in a circle of radius 2 m', 'walk 3 m forward, then stand', "
            "or 'in place' if the pelvis path should not be controlled."
        )
    path = None
    if segments and any(not isinstance(s, traj_mod.Hold) for s in segments):
        path = SegmentTrajectory(segments=segments, speed=speed or parsed.speed)
    draft_keyframes = [DraftKeyframe(source=k.source, frame=k.frame, description=k.description) for k in keyframes]
    for ev in parsed.events:
        if ev.pose is not None:
            draft_keyframes.append(DraftKeyframe(source=f"pose:{ev.pose}", frame=ev.frame, description=ev.phrase))
        else:
            notes.append(f"'{ev.phrase}' at frame {ev.frame}: no library pose for it; it stays in the prompt only")
    prompt = parsed.prompt or ("a person moves through the given poses" if keyframes else "")
    if not (length or parsed.length) and path is not None:
        # No length given: the motion ends with its path (as long as its last keyframe needs).
        natural = traj_mod.path_frames(segments, frames=MAX_FRAMES, speed=speed or parsed.speed)
        latest = max((k.frame + 1 for k in draft_keyframes if k.frame is not None), default=0)
        length = max(natural, latest, MIN_PATH_FRAMES) if natural is not None and latest <= MAX_FRAMES else None
    return PlanDraft(
        prompt=prompt or "a person stands",
        length=length or parsed.length or MAX_FRAMES,
        trajectory=path,
        keyframes=draft_keyframes,
        questions=questions,
        notes=notes,
    )


# --- composing a spec --------------------------------------------------------------------------


@dataclass
class PlanInputs:
    """Everything ``ikmo plan`` was given besides the words."""

    keyframes: list[KeyframeRequest] = field(default_factory=list)
    video: Path | None = None
    video_keyframes: int | None = None
    video_times: list[float] | None = None
    estimator: PoseEstimator | None = None
    smpl_model: Path | None = None
    captions: bool = True
    facing: Literal["path", "camera"] = "path"


def compose_spec(draft: PlanDraft, inputs: PlanInputs | None = None, *, request: str | None = None, planner: str = "rule-based") -> MotionSpec:
    """Load the poses a draft names, place them in time and along the path, caption them, validate."""
    inputs = inputs or PlanInputs()
    notes = list(draft.notes)
    length = draft.length
    # The user's keyframes by source, in order: one pose file may be given at several frames.
    provided: dict[str, list[KeyframeRequest]] = {}
    for k in inputs.keyframes:
        provided.setdefault(k.source, []).append(k)
    sources: list[str] = []
    estimates: list[PoseEstimate] = []
    frames: list[int | None] = []
    descriptions: list[str | None] = []
    video_flags: list[bool] = []
    # The user's keyframes always count, even if a draft forgot one.
    wanted = list(draft.keyframes)
    named = [k.source for k in wanted]
    for k in inputs.keyframes:
        if k.source in named:
            named.remove(k.source)
        else:
            wanted.append(DraftKeyframe(source=k.source, frame=k.frame, description=k.description))
    for dk in wanted:
        queue = provided.get(dk.source)
        req = queue.pop(0) if queue else None
        if req is not None and req.pose is not None:
            est = PoseEstimate(pose=np.asarray(req.pose, dtype=np.float32), source=dk.source, estimator="given")
        else:
            est = load_pose_estimate(dk.source, estimator=inputs.estimator, smpl_model=inputs.smpl_model)
        notes += est.notes
        sources.append(dk.source)
        estimates.append(est)
        frame = req.frame if req is not None and req.frame is not None else dk.frame
        frames.append(frame)
        descriptions.append(dk.description if dk.description and not dk.source.startswith("pose:") else None)
        video_flags.append(False)
    if inputs.video is not None:
        from ikmo.agents.video import video_keyframes

        vk = video_keyframes(inputs.video, n=inputs.video_keyframes, times=inputs.video_times, length=length, estimator=inputs.estimator)
        notes += vk.notes
        for est, f in zip(vk.estimates, vk.frames, strict=True):
            notes += est.notes
            sources.append(est.source)
            estimates.append(est)
            frames.append(f)
            descriptions.append(None)
            video_flags.append(True)
    # Time order: placed keyframes sorted by frame, unplaced ones keep their order among them.
    order = _time_order(frames)
    estimates = [estimates[i] for i in order]
    sources = [sources[i] for i in order]
    frames = [frames[i] for i in order]
    descriptions = [descriptions[i] for i in order]
    video_flags = [video_flags[i] for i in order]
    placed = place_frames([e.pose.astype(np.float64) for e in estimates], frames, length=length) if estimates else []
    for i, (f_in, f_out) in enumerate(zip(frames, placed, strict=True)):
        if f_in is None:
            notes.append(f"{sources[i]}: placed at frame {f_out}")
    # Path for facing and placement.
    points = mask = heading = None
    if draft.trajectory is not None:
        planned = traj_mod.render_path(
            draft.trajectory.segments, frames=length, fps=FPS, speed=draft.trajectory.speed,
            start=draft.trajectory.start, heading=draft.trajectory.heading, height=draft.trajectory.height,
        )  # fmt: skip
        points, mask, heading = planned.points, planned.mask, planned.heading
        notes += planned.notes
        notes.append(
            "path: " + "; ".join(f"{s.type} {d:.1f} s at {v:.2f} m/s" if v else f"{s.type} {d:.1f} s" for s, v, d in zip(planned.segments, planned.speeds, planned.durations, strict=True))
        )
    keyframes = []
    video_turn = None
    for est, src, frame, desc, is_video in zip(estimates, sources, placed, descriptions, video_flags, strict=True):
        pose = est.pose.astype(np.float64)
        if inputs.facing == "camera":
            oriented, how = pose.astype(np.float32), "kept the facing seen by the camera"
        elif is_video:
            # One common turn keeps the clip's turns between frames.
            if video_turn is None:
                _, how = orient_pose(pose, frame, points, mask, heading)
                idx = np.flatnonzero(mask) if mask is not None else np.array([], int)
                video_turn = float(heading[int(idx[np.argmin(np.abs(idx - frame))])]) if len(idx) else 0.0  # type: ignore[index]
            from ikmo.agents.geometry import rot_y

            oriented = ((pose - pose[0]) @ rot_y(video_turn).T + pose[0]).astype(np.float32)
            if points is not None and mask is not None and mask.any():
                idx = np.flatnonzero(mask)
                near = int(idx[np.argmin(np.abs(idx - frame))])
                oriented[:, [0, 2]] += points[near, [0, 2]] - oriented[0, [0, 2]]
            how = "video pose turned with the clip's first pose"
        else:
            oriented, how = orient_pose(pose, frame, points, mask, heading)
        caption = desc or (describe_pose(oriented) if inputs.captions else None)
        keyframes.append(
            Keyframe(
                frame=frame,
                pose=[tuple(round(float(v), 5) for v in row) for row in oriented],  # type: ignore[misc]
                source=src,
                description=caption,
                guessed_joints=est.guessed_joints,
                joint_mask=est.joint_mask if est.guessed_joints else None,
            )
        )
        notes.append(f"{src}: {how}")
    prompt = draft.prompt
    if inputs.captions:
        generic = describe_pose(neutral_pose())
        # Poses the words already name (timed actions) are in the prompt; describe the others, in time order.
        from_words = {dk.source for dk in draft.keyframes if dk.source.startswith("pose:")} - set(provided)
        captions_in_order = [
            k.description for k in keyframes
            if k.description and k.description != generic and k.source not in from_words
            and k.description.lower() not in prompt.lower()
        ]  # fmt: skip
        if captions_in_order:
            prompt = prompt.rstrip(".") + ". Poses along the way: " + "; then ".join(_dedupe(captions_in_order))
    estimators = sorted({e.estimator for e in estimates})
    provenance = Provenance(
        created_by=f"ikmo {_ikmo_version} plan",
        planner=planner,
        request=request,
        inputs=sorted({s for s in sources if not s.startswith("pose:")} | ({str(inputs.video)} if inputs.video else set())),
        estimator=", ".join(estimators) if estimators else None,
        notes=notes,
    )
    try:
        return MotionSpec(prompt=prompt, length=length, keyframes=keyframes, trajectory=draft.trajectory, provenance=provenance)
    except ValidationError as e:
        raise SpecError(f"the plan does not make a valid MotionSpec:\n{format_validation_error(e)}") from None


def _dedupe(items: list[str]) -> list[str]:
    out: list[str] = []
    for s in items:
        if not out or out[-1] != s:
            out.append(s)
    return out


def _time_order(frames: Sequence[int | None]) -> list[int]:
    """Indices in time order: stated frames sorted, unplaced keyframes stay after their predecessor."""
    keyed = []
    last = -1.0
    for i, f in enumerate(frames):
        if f is not None:
            last = float(f)
            keyed.append((last, 0, i))
        else:
            keyed.append((last, 1, i))  # right after the previous stated frame, in given order
    return [i for *_, i in sorted(keyed)]


def plan(text: str, inputs: PlanInputs | None = None, *, trajectory: str | None = None, length: int | None = None, speed: float | None = None) -> MotionSpec:
    """Offline, in one call: words (+ keyframes, video, inline path) → a validated MotionSpec."""
    inputs = inputs or PlanInputs()
    draft = rule_based_draft(text, keyframes=inputs.keyframes, trajectory=trajectory, length=length, speed=speed)
    return compose_spec(draft, inputs, request=text)
