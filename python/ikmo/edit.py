"""Editing a motion a user already has: regenerate a span, or the frames between every Nth.

``span`` mode holds the frames outside ``[start, stop)`` and regenerates the frames inside it:
a window of at most the model's length around the span is moved into the model's frame (its
first pelvis above the origin, facing +Z), the held frames become controls (the pelvis on every
held frame of the window; the whole pose, as keyframes, on the held frames next to the span),
the model fills the span, and the result is moved back. The file written has the
input's own joints outside the span, bit for bit, and the generated span joined to them: any
generated span cross-fades from the input's own frames over the first and last frames inside
it, and the span's bones take the input's lengths.

``fill`` mode keeps every Nth frame as a keyframe (whole pose and pelvis) and regenerates the
rest: the in-betweening use, measured as the evaluation's ``every10`` level.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ikmo.agents.geometry import facing_yaw, rot_y
from ikmo.errors import ShapeError, SpecError
from ikmo.motion_file import MotionFile
from ikmo.spec import MotionSpec

if TYPE_CHECKING:
    from ikmo.pipeline import GenerationOptions, IKMoPipeline

#: Held frames on each side of the span whose poses are keyframes (the join), every JOIN_STEP-th
#: of them (a mocap foot can move faster between two frames than a spec's keyframes may).
JOIN_FRAMES = 10
JOIN_STEP = 3
#: With the input's path kept, its pelvis is a target every PATH_STEP-th frame inside the span.
#: Without it, Motion Optimization's refinement (no denoiser) gets the span from one held side to
#: the other with unhuman speeds: on a 3 s span of a walk it ran 3 m ahead of the input and back.
PATH_STEP = 5
#: Context frames on each side of the span the window takes where the motion has them.
CONTEXT_FRAMES = 40
#: Frames inside the span over which the input's own motion cross-fades into the generated one.
BLEND_FRAMES = 8


@dataclass(frozen=True)
class Placement:
    """The rigid move from a motion's world into the model's frame (pelvis at frame 0 above the
    origin, facing +Z) and back."""

    origin: np.ndarray  # [3], the pelvis's x/z at the window's first frame (y 0)
    yaw: float  # the window's first frame faces this heading

    @classmethod
    def of(cls, pose: np.ndarray) -> Placement:
        """The placement that puts ``pose [J, 3]`` (the window's first frame) at the model's start."""
        pose = np.asarray(pose, np.float64)
        return cls(np.array([pose[0, 0], 0.0, pose[0, 2]]), facing_yaw(pose))

    def to_model(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, np.float64) - self.origin) @ rot_y(-self.yaw).T

    def to_world(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, np.float64) @ rot_y(self.yaw).T + self.origin


def parse_span(text: str, frames: int) -> tuple[int, int]:
    """``"40:120"`` → ``(40, 120)``: frames 40 to 119 are regenerated; checked against ``frames``."""
    a, sep, b = str(text).partition(":")
    try:
        start, stop = int(a), int(b)
    except ValueError:
        raise SpecError(f"--span {text!r}: expected START:STOP in frames, e.g. 40:120") from None
    if not sep:
        raise SpecError(f"--span {text!r}: expected START:STOP in frames, e.g. 40:120")
    check_span((start, stop), frames)
    return start, stop


def check_span(span: tuple[int, int], frames: int) -> None:
    start, stop = span
    if not 0 <= start < stop <= frames:
        raise SpecError(f"span {start}:{stop}: must lie inside the motion's {frames} frames (0 <= start < stop <= {frames})")
    if start == 0 and stop == frames:
        raise SpecError(f"span {start}:{stop} is the whole motion; nothing would be held (use `ikmo generate`)")


def check_motion(motion: MotionFile, pipeline: IKMoPipeline, where: str) -> None:
    """The input must be on the model's skeleton and frame rate."""
    skel = pipeline.skeleton
    if motion.skeleton != skel.name:
        raise ShapeError(f"{where}: a {motion.skeleton} motion, but the model generates {skel.name} motions")
    if abs(motion.fps - skel.fps) > 1e-6:
        raise ShapeError(f"{where}: {motion.fps:g} fps, the model's is {skel.fps:g} fps (convert it with `ikmo data convert`)")
    if not np.isfinite(motion.joints).all():
        raise ShapeError(f"{where}: its joints hold NaN or infinity")


def window_of(span: tuple[int, int], frames: int, max_frames: int) -> tuple[int, int]:
    """``[lo, hi)``: the span with up to ``CONTEXT_FRAMES`` of context each side, at most ``max_frames``."""
    start, stop = span
    if stop - start > max_frames - 2:
        raise SpecError(f"span {start}:{stop}: {stop - start} frames; one edit regenerates at most {max_frames - 2}")
    room = max_frames - (stop - start)
    before = min(start, CONTEXT_FRAMES, room // 2)
    after = min(frames - stop, CONTEXT_FRAMES, room - before)
    before = min(start, room - after, CONTEXT_FRAMES)
    return start - before, stop + after


def span_spec(
    joints: np.ndarray, span: tuple[int, int], prompt: str, keyframes: list[dict], keep_path: bool = True
) -> MotionSpec:
    """The spec of the window ``joints [W, J, 3]`` (model frame) with ``span`` (window frames)
    regenerated: the pelvis on every held frame, the held poses as keyframes next to the span,
    and with ``keep_path`` the input's pelvis every ``PATH_STEP``-th frame inside the span."""
    w = len(joints)
    start, stop = span
    held = np.ones(w, bool)
    held[start:stop] = False
    if keep_path:
        held[start + PATH_STEP - 1 : stop : PATH_STEP] = True
    join = np.zeros(w, bool)  # every JOIN_STEP-th held frame next to the span: real poses, not a spec's jumps
    join[np.arange(start - 1, max(-1, start - 1 - JOIN_FRAMES), -JOIN_STEP)] = True
    join[np.arange(stop, min(w, stop + JOIN_FRAMES), JOIN_STEP)] = True
    points = [joints[t, 0].tolist() if held[t] else None for t in range(w)]
    held_poses = [{"frame": int(t), "pose": joints[t].tolist(), "source": "held input frame"} for t in np.flatnonzero(join)]
    data = {"prompt": prompt, "length": w, "trajectory": {"kind": "dense", "points": points},
            "keyframes": sorted(held_poses + keyframes, key=lambda k: k["frame"]),
            "provenance": {"planner": "edit", "notes": [f"span {start}:{stop} of the window"]}}  # fmt: skip
    return MotionSpec.from_data(data, where="the edit")


def fill_frames(frames: int, every: int) -> list[int]:
    """The frames ``--fill every`` keeps: every ``every``-th, and the last (so nothing is extrapolated)."""
    kept = list(range(0, frames, every))
    if kept[-1] != frames - 1:
        kept.append(frames - 1)
    return kept


def regenerated_frames(frames: int, span: tuple[int, int] | None = None, fill: int | None = None) -> np.ndarray:
    """``[frames]`` which frames of the input an edit regenerates (the rest are held exactly)."""
    out = np.zeros(frames, bool)
    if span is not None:
        out[span[0] : span[1]] = True
    if fill is not None:
        out[:] = True
        out[fill_frames(frames, fill)] = False
    return out


def fill_spec(joints: np.ndarray, every: int, prompt: str, spline_path: bool = True) -> MotionSpec:
    """Every ``every``-th frame of ``joints [T, J, 3]`` (model frame) as a keyframe, its pelvis on
    the trajectory; with ``spline_path`` the pelvis also follows a shape-preserving cubic (PCHIP)
    through the kept pelvis points on the frames between, every PATH_STEP-th (the kept frames say
    where the body is; between them a walk's pelvis does not wander off a smooth path)."""
    frames = fill_frames(len(joints), every)
    points = [joints[t, 0].tolist() if t in frames else None for t in range(len(joints))]
    if spline_path and len(frames) >= 3:
        from scipy.interpolate import PchipInterpolator

        curve = PchipInterpolator(frames, joints[frames, 0], axis=0)
        for t in range(len(joints)):
            if points[t] is None and (t - frames[0]) % PATH_STEP == 0:
                points[t] = curve(t).tolist()
    keyframes = [{"frame": t, "pose": joints[t].tolist(), "source": f"input frame {t}"} for t in frames]
    return MotionSpec.from_data({"prompt": prompt, "length": len(joints), "trajectory": {"kind": "dense", "points": points},
                                 "keyframes": keyframes, "provenance": {"planner": "edit", "notes": [f"fill every {every}"]}},
                                where="the edit")  # fmt: skip


def join(inp: np.ndarray, gen: np.ndarray, span: tuple[int, int], parents: np.ndarray) -> np.ndarray:
    """``inp`` with ``gen``'s span frames cross-faded from the input's own at each held side and
    the span's bones at the input's (median) lengths."""
    out = np.array(inp, np.float64, copy=True)
    start, stop = span
    part = np.array(gen[start:stop], np.float64, copy=True)
    n = len(part)
    # Cross-fade from the input's own frames at each held side (smoothstep over BLEND_FRAMES):
    # position and speed carry on through the boundary.
    x = np.clip(1.0 - (np.arange(n) + 0.5) / BLEND_FRAMES, 0.0, 1.0)
    fade = x * x * (3 - 2 * x)
    w = np.maximum(fade if start > 0 else 0.0, fade[::-1] if stop < len(inp) else 0.0)
    part = (1 - w)[:, None, None] * part + w[:, None, None] * np.asarray(inp[start:stop], np.float64)
    child = np.flatnonzero(parents >= 0)
    lengths = np.median(np.linalg.norm(inp[:, child] - inp[:, parents[child]], axis=-1), axis=0)
    fixed = part.copy()
    for k, j in enumerate(child):  # parents first: each bone keeps its direction at the input's length
        bone = part[:, j] - part[:, parents[j]]
        fixed[:, j] = fixed[:, parents[j]] + bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-9) * lengths[k]
    out[start:stop] = fixed
    return out.astype(np.float32)


def edit_motion(
    pipeline: IKMoPipeline,
    motion: MotionFile,
    *,
    span: tuple[int, int] | None = None,
    fill: int | None = None,
    text: str | None = None,
    keyframes: list[dict] | None = None,
    keep_path: bool = True,
    options: GenerationOptions | None = None,
    where: str = "the input motion",
) -> MotionFile:
    """``motion`` with ``span`` regenerated (or, with ``fill``, everything but every ``fill``-th
    frame); ``keyframes`` (spec keyframes at frames of the input, inside the span; their poses
    face +Z, the heading the edit's window starts in) shape the span; ``keep_path``: the span
    follows the input's pelvis path (every ``PATH_STEP``-th frame), else only its ends are held."""
    check_motion(motion, pipeline, where)
    frames = len(motion.joints)
    max_frames = pipeline.ckpt.model_cfg.max_frames
    prompt = text or motion.text or "a person moves"
    if (span is None) == (fill is None):
        raise SpecError("edit: give a span (--span START:STOP) or --fill EVERY, not both")
    if fill is not None:
        if fill < 2:
            raise SpecError(f"--fill {fill}: keep every Nth frame with N >= 2")
        if frames > max_frames:
            raise SpecError(f"--fill: {where} has {frames} frames; the model fills at most {max_frames} at once")
        place = Placement.of(motion.joints[0])
        local = place.to_model(motion.joints)
        spec = fill_spec(local, fill, prompt)
        lo, hi, inner = 0, frames, (0, frames)
    else:
        check_span(span, frames)
        lo, hi = window_of(span, frames, max_frames)
        place = Placement.of(motion.joints[lo])
        local = place.to_model(motion.joints[lo:hi])
        inner = (span[0] - lo, span[1] - lo)
        moved = []
        for kf in keyframes or []:
            if not span[0] <= kf["frame"] < span[1]:
                raise SpecError(f"keyframe at frame {kf['frame']}: outside the span {span[0]}:{span[1]}, where the input is held")
            moved.append({**kf, "frame": kf["frame"] - lo})  # a pose faces +Z: the heading the window starts in
        spec = span_spec(local, inner, prompt, moved, keep_path)
    generated = pipeline.generate_spec(spec, options=options)[0]
    world = place.to_world(generated.joints)
    parents = np.asarray(pipeline.skeleton.parents)
    if fill is not None:
        regenerated = regenerated_frames(frames, fill=fill)
        joints = np.where(regenerated[:, None, None], world, motion.joints).astype(np.float32)
    else:
        window = join(motion.joints[lo:hi], world, inner, parents)
        joints = np.array(motion.joints, np.float32, copy=True)
        joints[lo:hi] = window
    meta = {**generated.meta, "edit": {"input": where, "span": list(span) if span else None, "fill": fill,
                                       "window": [lo, hi]}}  # fmt: skip
    meta.pop("pelvis_correction_m", None)
    return replace(MotionFile(joints=joints, skeleton=motion.skeleton, fps=motion.fps, text=prompt), meta=meta)
