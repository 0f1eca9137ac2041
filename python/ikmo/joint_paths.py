"""Joint paths from files: ``--joint-path JOINT:FILE`` and ``--body-path JOINT:FILE``.

A path file holds one target per row: ``x, y, z`` (metres) for frames 0, 1, 2, ... or
``frame, x, y, z`` for the frames it names. ``.npy`` (``[N, 3]`` or ``[N, 4]``), ``.json`` (a list
of rows, or ``{"frames": [...], "points": [...]}``) and ``.csv`` (an optional header line) are
read. Bad files fail with the file, the row and what was expected; nothing is generated.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ikmo.errors import SpecError
from ikmo.skeleton import HUMANML3D
from ikmo.spec import JointPath, MotionSpec


def _rows(path: Path) -> tuple[np.ndarray | None, np.ndarray]:
    """``(frames or None, points [N, 3])`` of a path file."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            data = np.load(path, allow_pickle=False)
        elif suffix == ".json":
            raw = json.loads(path.read_text(encoding="utf-8"))
            if isinstance(raw, dict):
                if set(raw) != {"frames", "points"}:
                    raise SpecError(f"{path}: expected a list of rows or {{\"frames\": [...], \"points\": [...]}}, got keys {sorted(raw)}")
                frames = np.asarray(raw["frames"])
                points = np.asarray(raw["points"], dtype=np.float64)
                if frames.ndim != 1 or points.shape != (len(frames), 3):
                    raise SpecError(f"{path}: expected one [x, y, z] point per frame, got {len(frames)} frames and points of shape {list(points.shape)}")
                return _frames(frames, path), _finite(points, path)
            data = np.asarray(raw, dtype=np.float64)
        elif suffix == ".csv":
            with path.open(newline="", encoding="utf-8") as f:
                rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
            if rows and not _numeric(rows[0]):
                rows = rows[1:]  # a header line
            data = np.asarray([[float(c) for c in r] for r in rows], dtype=np.float64)
        else:
            raise SpecError(f"{path}: expected a .npy, .json or .csv path file")
    except FileNotFoundError:
        raise SpecError(f"{path}: no such path file") from None
    except (ValueError, json.JSONDecodeError) as e:
        raise SpecError(f"{path}: cannot read the path ({e}); expected rows of x, y, z or frame, x, y, z") from None
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] not in (3, 4) or len(data) == 0:
        raise SpecError(f"{path}: expected rows of x, y, z (one per frame from 0) or frame, x, y, z; got shape {list(data.shape)}")
    if data.shape[1] == 3:
        return None, _finite(data, path)
    return _frames(data[:, 0], path), _finite(data[:, 1:], path)


def _numeric(row: list[str]) -> bool:
    try:
        [float(c) for c in row]
    except ValueError:
        return False
    return True


def _finite(points: np.ndarray, path: Path) -> np.ndarray:
    bad = np.flatnonzero(~np.isfinite(points).all(axis=-1))
    if len(bad):
        raise SpecError(f"{path}: row {int(bad[0])} holds NaN or infinity; give a number for every target (leave a frame out instead)")
    return points


def _frames(frames: np.ndarray, path: Path) -> np.ndarray:
    frames = np.asarray(frames, dtype=np.float64)
    whole = np.isfinite(frames) & (frames == np.round(frames)) & (frames >= 0)
    if not whole.all():
        k = int(np.flatnonzero(~whole)[0])
        raise SpecError(f"{path}: row {k} has frame {frames[k]!r}; frames are whole numbers from 0")
    return frames.astype(int)


def parse_path_arg(text: str) -> tuple[str, Path]:
    """``JOINT:FILE`` → (joint name, file); the joint must exist."""
    joint, sep, file = text.partition(":")
    if not sep or not file:
        raise SpecError(f"{text!r}: expected JOINT:FILE, e.g. right_wrist:circle.npy")
    if joint not in HUMANML3D.joint_names:
        raise SpecError(f"{text!r}: unknown joint {joint!r}; the joints are: {', '.join(HUMANML3D.joint_names)}")
    return joint, Path(file)


def load_joint_path(text: str) -> JointPath:
    """The :class:`~ikmo.spec.JointPath` of a ``JOINT:FILE`` argument."""
    joint, path = parse_path_arg(text)
    frames, points = _rows(path)
    frames = np.arange(len(points)) if frames is None else frames
    try:
        return JointPath(joint=joint, frames=frames.tolist(), points=points.tolist(), source=str(path))
    except ValueError as e:
        raise SpecError(f"{path}: {e}") from None


def add_paths(spec: MotionSpec, joint_paths: list[str] = (), body_paths: list[str] = ()) -> MotionSpec:
    """``spec`` with the ``--joint-path`` / ``--body-path`` arguments' paths added (validated again)."""
    if not joint_paths and not body_paths:
        return spec
    data = spec.model_dump(mode="json")
    data["joint_paths"] = data.get("joint_paths", []) + [load_joint_path(t).model_dump(mode="json") for t in joint_paths]
    data["body_paths"] = data.get("body_paths", []) + [load_joint_path(t).model_dump(mode="json") for t in body_paths]
    return MotionSpec.from_data(data, where="the spec with --joint-path/--body-path")
