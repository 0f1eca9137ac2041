"""Captions written from a motion's geometry: what the legs, trunk and arms do over time.

The corpora's captions are few and repetitive (81 distinct first captions in the test split,
mostly Bandai paraphrases), so a text encoder learns little from them. These rules read a clip's
joints and say, in varied words: how it moves over the ground (stands, walks, runs; forward,
back, to a side; turns left or right, in a circle), what it does vertically (jumps, crouches),
and the salient poses of its beginning, middle and end (``ikmo.agents.captions``'s posecode
rules: arms raised, a lunge, hands on the hips ...). Left and right are the person's own; the
first frame faces +Z (HumanML3D's canonical frame), so the person's left is +X.

``ikmo data captions`` writes them to ``texts_generated/`` beside ``texts/``: training may draw
them (``generated_captions`` in a training config), the evaluation keeps the original captions
as its fixed set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ikmo.skeleton import HUMANML3D

_J = {n: i for i, n in enumerate(HUMANML3D.joint_names)}
SUBJECTS = ("a person", "someone", "the person", "a figure")
STILL_SPEED = 0.25  # m/s mean over the clip: below, the person stays in place
RUN_SPEED = 1.9  # m/s: above, a run


@dataclass(frozen=True)
class MotionFacts:
    """What the rules measured, in words' units (metres, seconds, degrees)."""

    speed: float  # mean horizontal pelvis speed
    direction: str  # "forward", "backward", "to the left", "to the right", "around" (back to the start) or "" (in place)
    turn: float  # total change of facing, degrees, + = to the person's left
    jumps: bool
    crouches: bool
    arms: tuple[str, ...]  # arm actions: "waves both hands", "raises the left hand" ...
    poses: tuple[str, ...]  # salient pose phrase of the beginning, middle and end (deduplicated)


def _facing(joints: np.ndarray) -> np.ndarray:
    """Facing per frame (radians about +Y, 0 = +Z)."""
    from ikmo.agents.geometry import facing_yaw

    return np.array([facing_yaw(p) for p in joints])


def measure(joints: np.ndarray, fps: float = 20.0) -> MotionFacts:
    """The facts of a ``[T, 22, 3]`` motion in metres, y up."""
    from ikmo.agents.captions import pose_phrases

    t = len(joints)
    pelvis = joints[:, 0]
    step = np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=1)
    seconds = max(t - 1, 1) / fps
    speed = float(step.sum() / seconds)
    facing = np.unwrap(_facing(joints))
    turn = float(np.degrees(facing[-1] - facing[0]))
    shift = pelvis[-1] - pelvis[0]
    c, s = math.cos(facing[0]), math.sin(facing[0])
    forward, left = shift[0] * s + shift[2] * c, shift[0] * c - shift[2] * s
    direction = ""
    if speed >= STILL_SPEED:  # moving: which way it ends up from where it started ("around": back where it began)
        angle = math.degrees(math.atan2(left, forward))
        direction = "around" if math.hypot(forward, left) < 0.3 else "forward" if abs(angle) < 45 else "backward" if abs(angle) > 135 else (
            "to the left" if angle > 0 else "to the right")  # fmt: skip
    height = pelvis[:, 1]
    rest = float(np.median(height))
    feet = joints[:, [_J["left_ankle"], _J["right_ankle"], _J["left_foot"], _J["right_foot"]], 1].min(axis=1)
    jumps = bool(np.any((height - rest > 0.12) & (feet > 0.15)))
    crouches = bool(height.min() < 0.7 * max(rest, 0.5))
    arms = _arm_actions(joints)
    poses: list[str] = []
    for frame in (min(t - 1, t // 6), t // 2, max(0, t - 1 - t // 6)):
        phrases = [p for p in pose_phrases(joints[frame]) if p != "standing"]
        phrase = ", ".join(phrases[:2])
        if phrase and (not poses or poses[-1] != phrase):
            poses.append(phrase)
    return MotionFacts(speed, direction, turn, jumps, crouches, arms, tuple(poses))


def _swings(x: np.ndarray, amplitude: float = 0.08) -> int:
    """How many times ``x`` turns back after moving at least ``amplitude`` one way."""
    turns, anchor, direction = 0, x[0] if len(x) else 0.0, 0
    for v in x[1:]:
        if direction >= 0 and v < anchor - amplitude:
            turns, direction, anchor = turns + (direction > 0), -1, v
        elif direction <= 0 and v > anchor + amplitude:
            turns, direction, anchor = turns + (direction < 0), 1, v
        elif (direction > 0 and v > anchor) or (direction < 0 and v < anchor):
            anchor = v
    return turns


def _arm_actions(joints: np.ndarray) -> tuple[str, ...]:
    """Waving (a hand above the shoulder for most of the clip, going side to side at least three
    times by 8 cm or more) and raising (a hand that starts below the shoulder and goes 10 cm above
    it), per side, sides merged."""
    found: dict[str, str] = {}
    t = len(joints)
    for side in ("left", "right"):
        wrist, shoulder = joints[:, _J[f"{side}_wrist"]], joints[:, _J[f"{side}_shoulder"]]
        up = wrist[:, 1] > shoulder[:, 1]
        sideways = (wrist[:, 0] - joints[:, 0, 0])[up]
        if up.mean() > 0.4 and _swings(sideways) >= 3:
            found[side] = "waves"
        elif not up[: max(1, t // 8)].any() and (wrist[:, 1] > shoulder[:, 1] + 0.1).any():
            found[side] = "raises"
    if found.get("left") and found.get("left") == found.get("right"):
        return (f"{found['left']} both hands",)
    return tuple(f"{verb} the {side} hand" for side, verb in found.items())


def _locomotion(f: MotionFacts, rng: np.random.Generator) -> str:
    turning = abs(f.turn)
    side = "left" if f.turn > 0 else "right"
    if not f.direction:
        if turning > 150:
            return str(rng.choice(["turns around", "turns all the way around", f"turns around to the {side}"]))
        if turning > 60:
            return str(rng.choice([f"turns to the {side}", f"turns {side} on the spot"]))
        return str(rng.choice(["stands in place", "stays in place", "stands still"])) if not (f.jumps or f.crouches) else ""
    verb = "runs" if f.speed >= RUN_SPEED else str(rng.choice(["walks", "walks", "moves", "steps"]))
    if turning > 270:
        return f"{verb} in a circle to the {side}"
    if f.direction == "around":
        return f"{verb} around"
    if turning > 60:
        return f"{verb} {f.direction} and turns {side}" if f.direction == "forward" else f"{verb} {f.direction}, turning {side}"
    return f"{verb} {f.direction}"


def _vertical(f: MotionFacts, rng: np.random.Generator) -> list[str]:
    out = []
    if f.jumps:
        out.append(str(rng.choice(["jumps", "jumps up", "hops"])))
    if f.crouches:
        out.append(str(rng.choice(["crouches down", "squats down", "bends down low"])))
    return out


def _poses(f: MotionFacts, rng: np.random.Generator) -> str:
    if not f.poses:
        return ""
    if len(f.poses) == 1:
        return "with " + f.poses[0]
    joined = str(rng.choice([", then ", " and then ", ", later "])).join(f.poses)
    return "first " + joined if rng.random() < 0.5 else joined


def captions_for(joints: np.ndarray, rng: np.random.Generator, count: int = 3, fps: float = 20.0) -> list[str]:
    """``count`` distinct captions (fewer if the rules find fewer ways to say it)."""
    f = measure(joints, fps)
    out: list[str] = []
    for k in range(count * 4):
        subject = str(rng.choice(SUBJECTS))
        moving = _locomotion(f, rng)
        if f.arms and moving in ("stands in place", "stays in place", "stands still"):
            moving = ""  # "a person waves both hands", not "stands still and waves"
        actions = [a for a in (moving, *_vertical(f, rng), *f.arms) if a]
        pose = _poses(f, rng)
        style = k % 3
        if style == 0 and actions:
            text = f"{subject} " + " and ".join(actions)
        elif style == 1 and pose:
            text = f"{subject} moves, {pose}" if not actions else f"{subject} {actions[0]}, {pose}"
        else:
            parts = [" and ".join(actions)] if actions else ["moves"]
            text = f"{subject} {parts[0]}" + (f"; {pose}" if pose else "")
        text = text.strip().rstrip(",") + "."
        if text not in out:
            out.append(text)
        if len(out) == count:
            break
    return out


def write_generated_captions(root, *, per_clip: int = 3, progress: bool = True) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """Write ``texts_generated/<id>.txt`` for every clip of ``root/all.txt`` (whole clips; atomic
    per file; each clip's captions seeded by its id, so a rerun writes the same files).
    Returns (clips written, clips skipped as unreadable)."""
    import zlib
    from pathlib import Path

    from tqdm.auto import tqdm

    from ikmo import kinematics
    from ikmo.data import layout
    from ikmo.data.texts import Caption, format_line, tokenize
    from ikmo.skeleton import for_feature_dim
    from ikmo.utils.atomic import atomic_path

    root = Path(root)
    layout.check_folder(root)
    out = root / layout.GENERATED_TEXT_DIR
    out.mkdir(exist_ok=True)
    written = skipped = 0
    for name in tqdm(layout.read_split(root / "all.txt"), desc="captions", disable=not progress):
        path = root / layout.MOTION_DIR / f"{name}.npy"
        try:
            features = np.load(path, allow_pickle=False).astype(np.float32)
            skeleton = for_feature_dim(features.shape[1])
        except (OSError, ValueError, IndexError):
            skipped += 1
            continue
        if skeleton.name != "humanml3d" or len(features) < 2 or not np.isfinite(features).all():
            skipped += 1  # the pose rules are written for the 22-joint skeleton in metres
            continue
        joints = kinematics.recover_joints(features)
        rng = np.random.default_rng(zlib.crc32(name.encode()))
        lines = [format_line(Caption(c, tokenize(c))) for c in captions_for(joints, rng, per_clip, skeleton.fps)]
        with atomic_path(out / f"{name}.txt") as tmp:
            tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
        written += 1
    return written, skipped
