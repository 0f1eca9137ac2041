"""A BVH edit written back on the input's own hierarchy and frame rate.

``ikmo edit take.bvh --span A:B -o out.bvh`` edits the 22 joints the converter reads from the
take (20 fps, metres, Y up); this module puts the result back into the take itself:

* every source frame whose time touches no regenerated 20-fps frame (up to frame ``A - 1`` and
  from frame ``B`` on; with ``--fill N``, the kept frames) is the input's own line of text, so
  every joint of the file, fingers and twist bones included, is the input's there;
* each source frame inside is posed from the edited joints at its time (linear interpolation
  of the 20-fps frames): each of the 22 joints' source bones turns by the rotation that takes
  its original child vectors onto the edited ones (Kabsch over the children; the smallest
  rotation for a single child; a leaf keeps its local rotation), bones the map does not use
  ride along with their parents, and the root's position channels put the pelvis where the
  edit has it;
* the header (hierarchy, ``Frames``, ``Frame Time``) is the input's, byte for byte (its line
  endings and encoding kept).

Angles are written in each joint's own channel order, each the value nearest the input's at
that frame (no 360° jumps in the curves).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ikmo.data import bvh as bvh_format
from ikmo.data.mocap import MocapClip
from ikmo.errors import DataError
from ikmo.export.rig import kabsch, swing
from ikmo.skeleton import HUMANML3D
from ikmo.utils.atomic import write_bytes_atomic

_ROTATION_AXES = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}
_POSITION_AXES = {"xposition": 0, "yposition": 1, "zposition": 2}


@dataclass(frozen=True)
class BvhTake:
    """A BVH file as text and numbers: its header lines (kept as they are), one text line per
    frame, the channel values ``[T, C]``, each joint's channels and the parsed clip."""

    path: Path
    header: list[str]
    frame_lines: list[str]
    values: np.ndarray
    channels: list[tuple[str, ...]]
    clip: MocapClip
    newline: str = "\n"  # the file's own line ending


def read_take(path: str | Path) -> BvhTake:
    """Parse ``path`` keeping its text (the edit writes unchanged frames back verbatim)."""
    src = Path(path)
    raw = src.read_bytes()
    text = raw.decode("utf-8", errors="surrogateescape")  # any bytes come back as they were
    newline = "\r\n" if b"\r\n" in raw else "\n"
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    parsed = bvh_format.parse_lines(lines, src)
    i = parsed.frames_line
    body = [ln for ln in lines[i:] if ln.strip()]
    channels = [tuple(c.lower() for c in j.channels) for j in parsed.joints]
    return BvhTake(src, lines[:i], body, parsed.values, channels, parsed.clip, newline)


def _clip_rotations(clip: MocapClip) -> list[Rotation]:
    """Each joint's local rotations over the frames (``[T]`` each)."""
    q = np.roll(clip.rotations, -1, axis=-1)  # (w, x, y, z) → scipy's (x, y, z, w)
    return [Rotation.from_quat(q[:, j]) for j in range(clip.n_joints)]


def _forward(clip: MocapClip, local: list[Rotation], translations: dict[int, np.ndarray]) -> tuple[np.ndarray, list[Rotation]]:
    """Forward kinematics over the frames of ``local``: positions ``[F, S, 3]`` and each joint's
    global rotations (BVH's: a child sits at its parent plus the parent's rotation of its offset)."""
    n = len(local[0])
    pos = np.zeros((n, clip.n_joints, 3))
    rot: list[Rotation] = []
    for j, p in enumerate(clip.parents):
        offset = translations.get(j, np.tile(clip.offsets[j], (n, 1)))
        if p < 0:
            pos[:, j] = offset
            rot.append(local[j])
        else:
            pos[:, j] = pos[:, p] + rot[p].apply(offset)
            rot.append(rot[p] * local[j])
    return pos, rot


def changed_source_frames(regenerated: np.ndarray, source_fps: float, frames: int, fps: float = 20.0) -> np.ndarray:
    """The source frames an edit changes: those whose time touches a regenerated 20-fps frame
    (``regenerated [T20]``; a frame between two 20-fps frames touches both)."""
    regenerated = np.asarray(regenerated, bool)
    u = np.arange(frames) * fps / source_fps
    lo = np.minimum(np.floor(u + 1e-9).astype(np.int64), len(regenerated) - 1)
    hi = np.minimum(np.ceil(u - 1e-9).astype(np.int64), len(regenerated) - 1)
    return np.flatnonzero(regenerated[lo] | regenerated[hi])


def pose_span(take: BvhTake, blends: dict[str, dict[str, float]], edited: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Channel values ``[len(frames), C]`` posing the take's hierarchy on ``edited [len(frames), 22, 3]``
    (source units and axes) at ``frames``; the other channels' values as the input's."""
    clip = take.clip
    local = [r[frames] for r in _clip_rotations(clip)]
    pos, rot = _forward(clip, local, {j: v[frames] for j, v in clip.translations.items()})
    index = {n: i for i, n in enumerate(clip.names)}
    names = HUMANML3D.joint_names
    parents = np.asarray(HUMANML3D.parents)
    main = [index[max(blends[n].items(), key=lambda kv: kv[1])[0]] for n in names]
    mapped = np.stack([sum(w * pos[:, index[s]] for s, w in blends[n].items()) for n in names], axis=1)  # [F, 22, 3]
    n_f = len(frames)
    delta: list[Rotation] = []
    for j in range(len(names)):
        children = np.flatnonzero(parents == j)
        if len(children) == 0:
            delta.append(delta[parents[j]])  # a leaf (head, hand, toe) keeps its local rotation
            continue
        old = mapped[:, children] - mapped[:, j : j + 1]
        new = edited[:, children] - edited[:, j : j + 1]
        if len(children) == 1:
            m = swing(old[:, 0], new[:, 0])
        else:
            m = np.stack([kabsch(old[f], new[f : f + 1])[0] for f in range(n_f)])
        delta.append(Rotation.from_matrix(m))
    target: dict[int, Rotation] = {}
    for j in range(len(names)):  # two joints blended from one source joint: the first decides
        target.setdefault(main[j], delta[j] * rot[main[j]])
    new_local, new_global = [], []
    for s, p in enumerate(clip.parents):
        original = local[s]
        if s in target:
            g = target[s]
            loc = g if p < 0 else new_global[p].inv() * g
        else:
            loc = original
            g = loc if p < 0 else new_global[p] * loc
        new_local.append(loc)
        new_global.append(g)
    translations = {j: v[frames].copy() for j, v in clip.translations.items()}
    root = clip.parents.index(-1)
    if root not in translations:
        raise DataError(f"{take.path}: the root joint {clip.names[root]!r} has no position channels, so the edit cannot move it")
    pelvis = main[0]
    placed, _ = _forward(clip, new_local, translations)
    translations[root] = translations[root] + (edited[:, 0] - placed[:, pelvis])
    return _channel_values(take, new_local, translations, frames)


def _channel_values(take: BvhTake, local: list[Rotation], translations: dict[int, np.ndarray], frames: np.ndarray) -> np.ndarray:
    out = take.values[frames].copy()
    col = 0
    for j, chans in enumerate(take.channels):
        rot_cols = [col + k for k, c in enumerate(chans) if c in _ROTATION_AXES]
        if rot_cols:
            order = "".join(_ROTATION_AXES[c] for c in chans if c in _ROTATION_AXES)
            if len(order) != 3 or len(set(order)) != 3:
                raise DataError(f"{take.path}: joint {take.clip.names[j]!r} rotates by {order} channels; an edit can be "
                                "written back only on joints with three distinct rotation axes")
            out[:, rot_cols] = nearest_euler(local[j], order, out[:, rot_cols])
        for k, c in enumerate(chans):
            if c in _POSITION_AXES and j in translations:
                out[:, col + k] = translations[j][:, _POSITION_AXES[c]]
        col += len(chans)
    return out


def nearest_euler(rotation: Rotation, order: str, before: np.ndarray) -> np.ndarray:
    """``[F, 3]`` intrinsic ``order`` angles (degrees) of ``rotation``, each frame the one of the
    two equivalent triples, ``(a, b, c)`` and ``(a + 180, 180 − b, c + 180)``, and of their 360°
    turns, nearest the input's angles ``before`` there, so a curve does not jump where the edit
    begins."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: exact, only not unique
        a = rotation.as_euler(order, degrees=True).reshape(len(before), 3)
    b = np.stack([a[:, 0] + 180.0, 180.0 - a[:, 1], a[:, 2] + 180.0], axis=-1)
    picks = [x + 360.0 * np.round((before - x) / 360.0) for x in (a, b)]
    far = [np.abs(p - before).sum(axis=1) for p in picks]
    return np.where((far[1] < far[0])[:, None], picks[1], picks[0])


def _format(values: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in values)


def write_edited_bvh(source: str | Path, edited_joints: np.ndarray, regenerated: np.ndarray, out: str | Path) -> dict[str, object]:
    """Write ``out``: the BVH ``source`` with the edit's 20-fps ``edited_joints [T, 22, 3]``
    (metres, Y up, the converter's world) posed into the source frames that touch a
    ``regenerated [T]`` frame; returns what was done (frames rewritten, source rate)."""
    from ikmo.data.converter import load_joints
    from ikmo.data.joint_maps import choose_map
    from ikmo.data.retarget import _rotation_to_y_up

    take = read_take(source)
    converted = load_joints(source)
    if any("mirrored" in n for n in converted.notes):
        raise DataError(f"{source}: the converter mirrored this take's left and right, so an edit cannot be written back onto "
                        "its hierarchy; write the edit with the default rig instead (-o OUT.npz --bvh OUT.bvh)")
    clip = take.clip
    if abs(converted.source_fps - clip.fps) > 1e-6:
        clip = clip.with_fps(converted.source_fps)
        take = replace(take, clip=clip)
    _, blends = choose_map(clip.names, take.path)
    edited = np.asarray(edited_joints, np.float64)
    expected = len(converted.joints)
    if edited.shape != (expected, 22, 3):
        raise DataError(f"edited joints: expected [{expected}, 22, 3] (the take at 20 fps), got {list(edited.shape)}")
    to_source = _rotation_to_y_up(converted.up)  # the converter maps source → Y up by its transpose
    in_source = (edited @ to_source) / converted.metres_per_unit
    frames = changed_source_frames(regenerated, clip.fps, clip.frames)
    u = frames * 20.0 / clip.fps
    i0 = np.minimum(np.floor(u).astype(np.int64), expected - 1)
    i1 = np.minimum(i0 + 1, expected - 1)
    w = (u - i0)[:, None, None]
    at_frames = in_source[i0] * (1 - w) + in_source[i1] * w
    values = pose_span(take, blends, at_frames, frames) if len(frames) else np.zeros((0, take.values.shape[1]))
    lines = list(take.frame_lines)
    for k, f in enumerate(frames):
        lines[f] = _format(values[k])
    text = take.newline.join([*take.header, *lines]) + take.newline
    write_bytes_atomic(Path(out), text.encode("utf-8", errors="surrogateescape"))
    return {"frames_rewritten": len(frames), "source_fps": clip.fps, "source_frames": clip.frames}
