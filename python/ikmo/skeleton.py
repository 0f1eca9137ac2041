"""Skeleton tables of HumanML3D (22 joints) and KIT-ML (21 joints).

The numbers live in Rust (``crates/ikmo-kin/src/skeleton.rs``); this module reads them from
the extension, so they are never typed twice. Without the extension (a torch-only install, the
GPU recipe) it reads ``assets/skeletons.json``, a copy the tests check against the Rust tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from ikmo.errors import ShapeError


@dataclass(frozen=True)
class FeatureSlices:
    """Where each group of values sits in a feature vector (HumanML3D layout)."""

    root_rot_vel: slice
    root_lin_vel: slice
    root_height: slice
    ric: slice
    rot: slice
    local_vel: slice
    contacts: slice


@dataclass(frozen=True, eq=False)
class Skeleton:
    """One dataset's skeleton: joints, bone directions, chains, feet, units and frame rate."""

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    raw_offsets: np.ndarray
    chains: tuple[tuple[int, ...], ...]
    feet_left: tuple[int, int]
    feet_right: tuple[int, int]
    face_joints: tuple[int, int, int, int]
    lower_legs: tuple[int, int]
    skating_feet: tuple[int, int]
    units_per_metre: float
    fps: float
    max_frames: int
    feature_dim: int
    position_dims: int
    target_offsets: np.ndarray | None
    contact_threshold: float

    @property
    def n_joints(self) -> int:
        return len(self.parents)

    @property
    def slices(self) -> FeatureSlices:
        j = self.n_joints
        ric = 4
        rot = ric + 3 * (j - 1)
        vel = rot + 6 * (j - 1)
        con = vel + 3 * j
        return FeatureSlices(
            root_rot_vel=slice(0, 1),
            root_lin_vel=slice(1, 3),
            root_height=slice(3, 4),
            ric=slice(ric, rot),
            rot=slice(rot, vel),
            local_vel=slice(vel, con),
            contacts=slice(con, con + 4),
        )

    @property
    def mirror_map(self) -> tuple[int, ...]:
        """Joint index of each joint's mirror image (left ↔ right by name)."""
        index = {n: i for i, n in enumerate(self.joint_names)}
        out = []
        for name in self.joint_names:
            if name.startswith("left_"):
                out.append(index["right_" + name[5:]])
            elif name.startswith("right_"):
                out.append(index["left_" + name[6:]])
            else:
                out.append(index[name])
        return tuple(out)

    @property
    def bones(self) -> tuple[tuple[int, int], ...]:
        """(parent, child) pairs, for drawing."""
        return tuple((p, c) for c, p in enumerate(self.parents) if p >= 0)

    def __repr__(self) -> str:
        return f"Skeleton({self.name!r}, {self.n_joints} joints, {self.feature_dim}-dim features, {self.fps} fps)"


@cache
def _bundled_tables() -> dict[str, Any]:
    """The Rust tables as a JSON copy (assets/skeletons.json, checked against them in the tests):
    what a torch-only install without the compiled extension reads, as on the GPU machine."""
    import json

    from ikmo.paths import assets_dir

    return json.loads((assets_dir() / "skeletons.json").read_text())


@cache
def get_skeleton(name: str) -> Skeleton:
    """The skeleton called ``name`` (``"humanml3d"`` or ``"kit"``)."""
    from ikmo.kinematics import _rust

    if _rust.available():
        try:
            t = _rust.skeleton_table(name)
        except ValueError as e:
            raise ShapeError(str(e)) from None
    else:
        t = _bundled_tables().get(name)
        if t is None or name.startswith("_"):
            raise ShapeError(f"unknown skeleton {name!r}: expected 'humanml3d' or 'kit'")
    return Skeleton(
        name=t["name"],
        joint_names=tuple(t["joint_names"]),
        parents=tuple(t["parents"]),
        raw_offsets=np.asarray(t["raw_offsets"], dtype=np.float32),
        chains=tuple(tuple(c) for c in t["chains"]),
        feet_left=tuple(t["feet_left"]),
        feet_right=tuple(t["feet_right"]),
        face_joints=tuple(t["face_joints"]),
        lower_legs=tuple(t["lower_legs"]),
        skating_feet=tuple(t["skating_feet"]),
        units_per_metre=float(t["units_per_metre"]),
        fps=float(t["fps"]),
        max_frames=int(t["max_frames"]),
        feature_dim=int(t["feature_dim"]),
        position_dims=int(t["position_dims"]),
        target_offsets=None if t["target_offsets"] is None else np.asarray(t["target_offsets"], dtype=np.float32),
        contact_threshold=float(t["contact_threshold"]),
    )


def resolve(skeleton: str | Skeleton) -> Skeleton:
    """Accept a skeleton or its name."""
    return skeleton if isinstance(skeleton, Skeleton) else get_skeleton(skeleton)


def for_joint_count(n_joints: int) -> Skeleton:
    """22 joints → HumanML3D, 21 → KIT."""
    if n_joints == 22:
        return get_skeleton("humanml3d")
    if n_joints == 21:
        return get_skeleton("kit")
    raise ShapeError(f"expected 22 (HumanML3D) or 21 (KIT) joints, got {n_joints}")


def for_feature_dim(dim: int) -> Skeleton:
    """263 features → HumanML3D, 251 → KIT."""
    if dim == 263:
        return get_skeleton("humanml3d")
    if dim == 251:
        return get_skeleton("kit")
    raise ShapeError(f"expected 263 (HumanML3D) or 251 (KIT) feature dims, got {dim}")


HUMANML3D = get_skeleton("humanml3d")
KIT = get_skeleton("kit")

__all__ = ["HUMANML3D", "KIT", "FeatureSlices", "Skeleton", "for_feature_dim", "for_joint_count", "get_skeleton", "resolve"]
