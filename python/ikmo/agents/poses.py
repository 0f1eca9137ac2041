"""A few named poses built on the HumanML3D skeleton, for requests like "kick at frame 100".

Each pose is a neutral stance with some bones pointed elsewhere (directions in the body frame:
X left, Y up, Z forward), rebuilt with the target skeleton's bone lengths and stood on the
floor, facing +Z. They are rough on purpose: they tell the model *when* an action peaks and
roughly how, while the prompt carries the style. ``--keyframe pose:NAME@FRAME`` uses them.
"""

from __future__ import annotations

import numpy as np

from ikmo.agents.geometry import (
    RIGID_DIRECTIONS,
    assemble_from_directions,
    bone_directions,
    neutral_pose,
    normalize,
    place_on_floor,
)
from ikmo.errors import SpecError
from ikmo.skeleton import HUMANML3D

_J = {n: i for i, n in enumerate(HUMANML3D.joint_names)}
_UPPER = ("spine2", "spine3", "neck", "head", "left_collar", "right_collar", "left_shoulder", "right_shoulder",
          "left_elbow", "right_elbow", "left_wrist", "right_wrist")  # fmt: skip


def _rot_x(deg: float) -> np.ndarray:
    """Rotation about +X: positive bends "up" toward "forward"."""
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _build(overrides: dict[str, tuple[float, float, float]], *, bend: float = 0.0) -> np.ndarray:
    dirs = bone_directions(neutral_pose())
    for name, d in overrides.items():
        dirs[_J[name]] = normalize(np.asarray(d, dtype=np.float64))
    if bend:
        r = _rot_x(bend)
        for name in _UPPER:
            dirs[_J[name]] = r @ dirs[_J[name]]
    pose = place_on_floor(assemble_from_directions(dirs))
    pose[:, [0, 2]] -= pose[0, [0, 2]]
    return pose.astype(np.float32)


def _mirror_spec(spec: dict[str, tuple[float, float, float]]) -> dict[str, tuple[float, float, float]]:
    out = {}
    for name, (x, y, z) in spec.items():
        other = name.replace("left_", "@").replace("right_", "left_").replace("@", "right_")
        out[other] = (-x, y, z)
    return out


_ARMS_UP = {"left_elbow": (0.15, 1, 0.05), "left_wrist": (0.1, 1, 0.05), "right_elbow": (-0.15, 1, 0.05), "right_wrist": (-0.1, 1, 0.05)}
_T_POSE = {"left_elbow": (1, 0, 0), "left_wrist": (1, 0, 0), "right_elbow": (-1, 0, 0), "right_wrist": (-1, 0, 0)}
_GUARD = {"left_elbow": (0.3, -0.6, 0.6), "left_wrist": (-0.2, 0.7, 0.5), "right_elbow": (-0.3, -0.6, 0.6), "right_wrist": (0.2, 0.7, 0.5)}
_KICK_RIGHT = {"right_knee": (0, -0.1, 1), "right_ankle": (0, 0.15, 1), "right_foot": (0, 0.6, 0.8), **_GUARD}
_LUNGE_LEFT = {
    "left_knee": (0, -0.25, 1), "left_ankle": (0, -1, 0), "right_knee": (0, -1, -0.25),
    "right_ankle": (0, -0.35, -1), "right_foot": (0, -0.8, 0.3),
    "left_elbow": (0.1, -1, 0.1), "right_elbow": (-0.1, -1, 0.1),
}  # fmt: skip
_KNEE_LEFT = {"left_knee": (0, 0, 1), "left_ankle": (0, -1, 0.1)}
_SIDE_KICK_LEFT = {"left_knee": (1, 0.25, 0), "left_ankle": (1, 0.25, 0), "left_foot": (0.4, 0, 0.9), **_GUARD}
_SQUAT = {
    "left_knee": (0.2, -0.3, 0.95), "left_ankle": (0, -1, -0.35), "right_knee": (-0.2, -0.3, 0.95),
    "right_ankle": (0, -1, -0.35), "left_elbow": (0.05, -0.05, 1), "left_wrist": (0, 0, 1),
    "right_elbow": (-0.05, -0.05, 1), "right_wrist": (0, 0, 1),
}  # fmt: skip


def _poses() -> dict[str, tuple[dict[str, tuple[float, float, float]], float]]:
    return {
        "stand": ({}, 0.0),
        "t-pose": (_T_POSE, 0.0),
        "arms-up": (_ARMS_UP, 0.0),
        "squat": (_SQUAT, 25.0),
        "lunge-left": (_LUNGE_LEFT, 0.0),
        "lunge-right": (_mirror_spec(_LUNGE_LEFT), 0.0),
        "kick-right": (_KICK_RIGHT, -10.0),
        "kick-left": (_mirror_spec(_KICK_RIGHT), -10.0),
        "side-kick-left": (_SIDE_KICK_LEFT, 0.0),
        "side-kick-right": (_mirror_spec(_SIDE_KICK_LEFT), 0.0),
        "knee-raise-left": (_KNEE_LEFT, 0.0),
        "knee-raise-right": (_mirror_spec(_KNEE_LEFT), 0.0),
        "bow": ({"left_elbow": (0, -1, 0), "right_elbow": (0, -1, 0)}, 60.0),
    }


ALIASES = {
    "kick": "kick-right", "front-kick": "kick-right", "side-kick": "side-kick-left", "lunge": "lunge-left",
    "knee-raise": "knee-raise-left", "raise-arms": "arms-up", "arms-raised": "arms-up", "tpose": "t-pose",
    "crouch": "squat", "bend": "bow", "ready": "stand", "neutral": "stand",
}  # fmt: skip


def names() -> list[str]:
    """Names of the library's poses."""
    return sorted(_poses())


def library_pose(name: str) -> np.ndarray:
    """The named pose ``[22, 3]`` (metres, on the floor, facing +Z)."""
    key = ALIASES.get(name.lower(), name.lower())
    table = _poses()
    if key not in table:
        raise SpecError(f"no library pose called {name!r}; known: {', '.join(names())}")
    overrides, bend = table[key]
    return _build(overrides, bend=bend)


def rigid_names() -> tuple[str, ...]:
    """The bones whose directions come from real data (for documentation and tests)."""
    return tuple(RIGID_DIRECTIONS)
