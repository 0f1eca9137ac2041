"""A parsed motion-capture take: one hierarchy, per-frame local rotations, forward kinematics.

BVH and ASF/AMC both become a :class:`MocapClip`, so mapping, resampling and FK are written
once. Conventions (BVH's): a joint's position is where its bone starts; its global rotation
is its parent's global rotation times its local rotation; a child sits at the parent's
position plus the parent's global rotation applied to the child's local translation (the
``OFFSET``, or the file's position channels where it animates them).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ikmo.data import _quat
from ikmo.errors import DataError


@dataclass(frozen=True)
class MocapClip:
    """One take. Joints are in topological order (a parent's index is below its children's)."""

    source: Path
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # [J, 3] rest local translation, source units
    rotations: np.ndarray  # [T, J, 4] local rotations (w, x, y, z)
    translations: dict[int, np.ndarray]  # joint -> [T, 3] animated local translation
    fps: float
    fps_header: float
    is_end: tuple[bool, ...] = ()
    metres_per_unit: float | None = None  # known from the file (ASF), else None
    format: str = "bvh"
    notes: tuple[str, ...] = field(default=())

    @property
    def frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise DataError(f"{self.source}: no joint named {name!r}") from None

    def with_fps(self, fps: float, note: str | None = None) -> MocapClip:
        """The same frames played at another rate (a header frame time known to be wrong)."""
        if not (np.isfinite(fps) and fps > 0):
            raise DataError(f"{self.source}: frame rate must be a positive number, got {fps}")
        return replace(self, fps=float(fps), notes=(*self.notes, note) if note else self.notes)

    def subset(self, keep: list[str]) -> MocapClip:
        """Only ``keep`` and their ancestors (FK of a 100-joint rig for 22 joints costs 22)."""
        needed: set[int] = set()
        for name in keep:
            j = self.index(name)
            while j >= 0 and j not in needed:
                needed.add(j)
                j = self.parents[j]
        order = sorted(needed)
        remap = {old: new for new, old in enumerate(order)}
        return replace(
            self,
            names=tuple(self.names[j] for j in order),
            parents=tuple(remap[self.parents[j]] if self.parents[j] >= 0 else -1 for j in order),
            offsets=self.offsets[order],
            rotations=self.rotations[:, order],
            translations={remap[j]: v for j, v in self.translations.items() if j in remap},
            is_end=tuple(self.is_end[j] for j in order) if self.is_end else (),
        )

    def resample(self, fps: float) -> MocapClip:
        """Frames at ``fps`` over the same duration: slerp of local rotations, lerp of translations.

        At an integer ratio (120 → 20) the new frames are exactly every n-th source frame, as in
        HumanML3D's own down-sampling.
        """
        if abs(fps - self.fps) < 1e-9:
            return self
        n_out = int(np.floor((self.frames - 1) * fps / self.fps + 1e-6)) + 1
        src = np.arange(n_out) * (self.fps / fps)
        i0 = np.minimum(np.floor(src + 1e-6).astype(np.int64), self.frames - 1)
        w = np.clip(src - i0, 0.0, 1.0)
        w[w < 1e-6] = 0.0
        i1 = np.minimum(i0 + 1, self.frames - 1)
        rot = _quat.slerp(self.rotations[i0], self.rotations[i1], w[:, None, None])
        trans = {j: v[i0] * (1.0 - w[:, None]) + v[i1] * w[:, None] for j, v in self.translations.items()}
        return replace(self, rotations=rot, translations=trans, fps=float(fps))

    def global_positions(self) -> np.ndarray:
        """Positions of every joint ``[T, J, 3]`` in source units and axes."""
        t = self.frames
        pos = np.zeros((t, self.n_joints, 3))
        rot = np.zeros((t, self.n_joints, 4))
        for j, p in enumerate(self.parents):
            local_t = self.translations.get(j)
            if local_t is None:
                local_t = np.broadcast_to(self.offsets[j], (t, 3))
            if p < 0:
                pos[:, j] = local_t
                rot[:, j] = self.rotations[:, j]
            else:
                pos[:, j] = pos[:, p] + _quat.rotate(rot[:, p], local_t)
                rot[:, j] = _quat.mul(rot[:, p], self.rotations[:, j])
        return pos

    def positions(self, names: list[str]) -> dict[str, np.ndarray]:
        """Global positions ``[T, 3]`` of the named joints, computing only what they need."""
        sub = self.subset(names)
        pos = sub.global_positions()
        return {n: pos[:, sub.names.index(n)] for n in names}


def snap_fps(fps: float) -> float:
    """``1 / 0.0333333`` is 30 fps: headers store a rounded frame time, so snap to a whole
    (or half) rate within 0.05 %."""
    for step in (1.0, 0.5):
        near = round(fps / step) * step
        if near > 0 and abs(fps - near) <= 5e-4 * near:
            return float(near)
    return float(fps)
