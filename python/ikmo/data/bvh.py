"""BVH reader: any hierarchy, any channel order, position channels on any joint.

Written here rather than taken from PyPI because the readers there build per-frame Python
objects (bvhio needs minutes for the open corpus that this one reads in seconds); ``bvhio``
is the independent reference in the tests, and hypothesis fuzzes this reader with broken
files (every failure is a :class:`~ikmo.errors.DataError` naming the file and line).

Semantics (those of Blender's and bvhio's readers): rotation channels compose in the listed
order as intrinsic rotations (``Zrotation Xrotation Yrotation`` → ``R = Rz·Rx·Ry``); position
channels *replace* the corresponding component of the joint's OFFSET. ``End Site`` nodes
become joints named ``<parent>_end``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ikmo.data import _quat
from ikmo.data.mocap import MocapClip, snap_fps
from ikmo.errors import DataError

_POSITION = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION = {"xrotation": "X", "yrotation": "Y", "zrotation": "Z"}


@dataclass
class _Token:
    text: str
    line: int


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    channels: tuple[str, ...] = ()
    is_end: bool = False


class _Tokens:
    """The header as tokens with line numbers; ROOT/JOINT names may contain spaces."""

    def __init__(self, lines: list[str], source: Path):
        self.source = source
        self.items: list[_Token] = []
        self.motion_line = -1
        for i, raw in enumerate(lines):
            line = raw.strip()
            if not line:
                continue
            parts = line.split(None, 1)
            rest = parts[1] if len(parts) > 1 else ""
            key = parts[0].upper()
            if key == "MOTION":
                self.items.append(_Token("MOTION", i + 1))
                self.motion_line = i
                break
            if key in ("ROOT", "JOINT"):
                name = rest.strip()
                opens = name.endswith("{")
                if opens:
                    name = name[:-1].strip()
                self.items.append(_Token(key, i + 1))
                self.items.append(_Token(name, i + 1))
                if opens:
                    self.items.append(_Token("{", i + 1))
                continue
            if key == "END":
                self.items.append(_Token("END", i + 1))
                if "{" in rest:
                    self.items.append(_Token("{", i + 1))
                continue
            for word in line.replace("{", " { ").replace("}", " } ").split():
                self.items.append(_Token(word, i + 1))
        self.pos = 0

    def error(self, line: int, msg: str) -> DataError:
        return DataError(f"{self.source}:{line}: {msg}")

    def next(self, what: str) -> _Token:
        if self.pos >= len(self.items):
            last = self.items[-1].line if self.items else 1
            raise self.error(last, f"file ends inside the HIERARCHY section (expected {what})")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> _Token:
        tok = self.next(f"'{word}'")
        if tok.text.upper() != word.upper():
            raise self.error(tok.line, f"expected '{word}', got '{tok.text}'")
        return tok

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            value = float(tok.text)
        except ValueError:
            raise self.error(tok.line, f"expected a number for {what}, got '{tok.text}'") from None
        if not np.isfinite(value):
            raise self.error(tok.line, f"{what} is not finite ('{tok.text}')")
        return value


def _parse_hierarchy(tokens: _Tokens) -> list[_Joint]:
    joints: list[_Joint] = []
    names: dict[str, int] = {}
    first = tokens.next("'HIERARCHY'")
    if first.text.upper() != "HIERARCHY":
        raise tokens.error(first.line, f"not a BVH file: expected 'HIERARCHY', got '{first.text[:40]}'")
    root = tokens.expect("ROOT")

    def add(name_tok: _Token, parent: int, is_end: bool = False) -> int:
        name = name_tok.text
        if not name:
            raise tokens.error(name_tok.line, "joint without a name")
        if name in names:
            if not is_end:
                raise tokens.error(name_tok.line, f"joint name {name!r} is used twice")
            k = 2
            while f"{name}#{k}" in names:
                k += 1
            name = f"{name}#{k}"
        names[name] = len(joints)
        joints.append(_Joint(name=name, parent=parent, line=name_tok.line, is_end=is_end))
        return len(joints) - 1

    def body(j: int) -> None:
        tokens.expect("{")
        tokens.expect("OFFSET")
        joints[j].offset = tuple(tokens.number(f"OFFSET of {joints[j].name!r}") for _ in range(3))  # type: ignore[assignment]
        if joints[j].is_end:
            return
        ch = tokens.expect("CHANNELS")
        count_tok = tokens.next("the channel count")
        try:
            count = int(count_tok.text)
        except ValueError:
            raise tokens.error(count_tok.line, f"expected a channel count, got '{count_tok.text}'") from None
        if not 0 <= count <= 6:
            raise tokens.error(count_tok.line, f"a joint has 0 to 6 channels, got {count}")
        chans: list[str] = []
        for _ in range(count):
            tok = tokens.next("a channel name")
            low = tok.text.lower()
            if tok.line != ch.line or (low not in _POSITION and low not in _ROTATION):
                raise tokens.error(
                    ch.line, f"CHANNELS of {joints[j].name!r} declares {count} channels but lists {len(chans)} valid ones"
                )
            if low in chans:
                raise tokens.error(ch.line, f"channel {tok.text} is listed twice for {joints[j].name!r}")
            chans.append(low)
        joints[j].channels = tuple(chans)

    stack = [add(tokens.next("the root name"), -1)]
    _ = root
    body(stack[0])
    while stack:
        tok = tokens.next("JOINT, End Site or '}'")
        key = tok.text.upper()
        if key == "JOINT":
            j = add(tokens.next("a joint name"), stack[-1])
            body(j)
            stack.append(j)
        elif key == "END":
            parent = stack[-1]
            j = add(_Token(f"{joints[parent].name}_end", tok.line), parent, is_end=True)
            body(j)
            tokens.expect("}")
        elif key == "}":
            stack.pop()
        elif key == "ROOT":
            raise tokens.error(tok.line, "a second ROOT inside the hierarchy (close the first with '}')")
        else:
            raise tokens.error(tok.line, f"expected JOINT, End Site or '}}', got '{tok.text[:40]}'")
    tok = tokens.next("'MOTION'")
    if tok.text.upper() == "ROOT":
        raise tokens.error(tok.line, "files with several ROOT hierarchies are not supported")
    if tok.text.upper() != "MOTION":
        raise tokens.error(tok.line, f"expected 'MOTION' after the hierarchy, got '{tok.text[:40]}'")
    return joints


def _header_value(lines: list[str], i: int, key: str, source: Path) -> tuple[float, int]:
    """``Frames: N`` / ``Frame Time: dt`` on the first non-empty line at or after ``i``."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise DataError(f"{source}:{len(lines)}: file ends before '{key}:'")
    line = lines[i].strip()
    if not line.lower().startswith(key.lower()):
        raise DataError(f"{source}:{i + 1}: expected '{key}: ...', got '{line[:40]}'")
    value = line[len(key) :].lstrip().lstrip(":").strip()
    try:
        return float(value), i + 1
    except ValueError:
        raise DataError(f"{source}:{i + 1}: '{key}' must be followed by a number, got '{value[:40]}'") from None


def _parse_frames(lines: list[str], start: int, n_frames: int, n_channels: int, source: Path) -> np.ndarray:
    body = lines[start:]
    while body and not body[-1].strip():
        body.pop()
    if n_channels == 0:
        return np.zeros((n_frames, 0))
    if len(body) < n_frames:
        raise DataError(
            f"{source}:{start + len(body)}: the header declares {n_frames} frames but the file ends after {len(body)} (truncated?)"
        )
    if len(body) > n_frames:
        raise DataError(f"{source}:{start + n_frames + 1}: more frame lines than the {n_frames} that 'Frames:' declares")
    try:
        values = np.array(" ".join(body).split(), dtype=np.float64)
    except ValueError:
        values = None
    if values is None or values.size != n_frames * n_channels:
        for k, line in enumerate(body):
            words = line.split()
            if len(words) != n_channels:
                raise DataError(
                    f"{source}:{start + k + 1}: frame {k} has {len(words)} values, the hierarchy declares {n_channels} channels"
                )
            try:
                np.array(words, dtype=np.float64)
            except ValueError:
                bad = next(w for w in words if not _is_float(w))
                raise DataError(f"{source}:{start + k + 1}: frame {k} holds '{bad[:40]}', which is not a number") from None
        raise DataError(f"{source}: frame values could not be read")  # pragma: no cover - unreachable
    values = values.reshape(n_frames, n_channels)
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.argwhere(bad.any(axis=1))[0, 0])
        raise DataError(f"{source}:{start + k + 1}: frame {k} holds a non-finite value (NaN or inf)")
    return values


def _is_float(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class ParsedBvh:
    """A BVH file's parts: the hierarchy, the frames' channel values, the frame rate, the
    clip they make, and the index of the first frame line (the edit keeps the text before it)."""

    joints: list[_Joint]
    values: np.ndarray
    clip: MocapClip
    frames_line: int


def parse_lines(lines: list[str], src: Path) -> ParsedBvh:
    """Parse a BVH file's lines (newlines already normalised); ``src`` names it in errors."""
    tokens = _Tokens(lines, src)
    if not tokens.items:
        raise DataError(f"{src}:1: empty file (not a BVH file)")
    joints = _parse_hierarchy(tokens)
    frames_f, next_i = _header_value(lines, tokens.motion_line + 1, "Frames", src)
    if frames_f != int(frames_f) or frames_f < 1:
        raise DataError(f"{src}:{next_i}: 'Frames' must be a positive whole number, got {frames_f:g}")
    dt, next_i = _header_value(lines, next_i, "Frame Time", src)
    if not (np.isfinite(dt) and 1e-4 < dt < 10.0):
        raise DataError(f"{src}:{next_i}: 'Frame Time' must be a positive number of seconds, got {dt:g}")
    n_channels = sum(len(j.channels) for j in joints)
    values = _parse_frames(lines, next_i, int(frames_f), n_channels, src)
    return ParsedBvh(joints, values, _build_clip(joints, values, 1.0 / dt, src), next_i)


def parse_bvh(text: str, source: str | os.PathLike[str] = "<string>") -> MocapClip:
    """Parse BVH text (``source`` names the file in errors)."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    return parse_lines(lines, Path(source)).clip


def read_bvh(path: str | os.PathLike[str]) -> MocapClip:
    """Read a ``.bvh`` file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataError(f"{p}: cannot read the file ({e.strerror or e})") from None
    return parse_bvh(data.decode("utf-8", errors="replace"), p)


def _build_clip(joints: list[_Joint], values: np.ndarray, fps: float, source: Path) -> MocapClip:
    t = values.shape[0]
    n = len(joints)
    offsets = np.array([j.offset for j in joints], dtype=np.float64)
    rotations = _quat.identity((t, n))
    translations: dict[int, np.ndarray] = {}
    by_order: dict[str, list[tuple[int, list[int]]]] = {}
    col = 0
    for index, joint in enumerate(joints):
        rot_cols: list[int] = []
        order = ""
        pos_cols: dict[int, int] = {}
        for name in joint.channels:
            if name in _ROTATION:
                order += _ROTATION[name]
                rot_cols.append(col)
            else:
                pos_cols[_POSITION[name]] = col
            col += 1
        if order:
            by_order.setdefault(order, []).append((index, rot_cols))
        if pos_cols:
            tr = np.repeat(offsets[index][None], t, axis=0)
            for axis, c in pos_cols.items():
                tr[:, axis] = values[:, c]
            translations[index] = tr
    for order, members in by_order.items():
        idx = [m[0] for m in members]
        cols = np.array([m[1] for m in members])  # [G, k]
        rotations[:, idx] = _quat.from_euler(order, values[:, cols])
    return MocapClip(
        source=source,
        names=tuple(j.name for j in joints),
        parents=tuple(j.parent for j in joints),
        offsets=offsets,
        rotations=rotations,
        translations=translations,
        fps=snap_fps(fps),
        fps_header=fps,
        is_end=tuple(j.is_end for j in joints),
        format="bvh",
    )
