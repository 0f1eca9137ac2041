"""``Mean.npy`` / ``Std.npy`` as HumanML3D computes them.

The mean is per dimension; the standard deviation is per dimension and then *averaged within
each feature group* (root rotation velocity, root linear velocity, root height, positions,
rotations, local velocities, foot contacts), so that no single joint dominates a group.
HumanML3D computes both over every motion file, mirrored copies included.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ikmo.errors import ShapeError
from ikmo.skeleton import Skeleton


def feature_groups(skeleton: Skeleton) -> list[slice]:
    s = skeleton.slices
    return [s.root_rot_vel, s.root_lin_vel, s.root_height, s.ric, s.rot, s.local_vel, s.contacts]


class RunningStats:
    """Mean and population std over many ``[T, D]`` arrays without holding them (float64 sums)."""

    def __init__(self, dim: int):
        self.dim = dim
        self.count = 0
        self._sum = np.zeros(dim)
        self._sq = np.zeros(dim)
        self._shift: np.ndarray | None = None  # first row, for numerical stability

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ShapeError(f"expected [T, {self.dim}] features, got {x.shape}")
        if self._shift is None:
            self._shift = x[0].copy()
        d = x - self._shift
        self.count += x.shape[0]
        self._sum += d.sum(axis=0)
        self._sq += (d * d).sum(axis=0)

    def mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        if self.count == 0 or self._shift is None:
            raise ShapeError("no frames to compute statistics from")
        m = self._sum / self.count
        var = np.maximum(self._sq / self.count - m * m, 0.0)
        return self._shift + m, np.sqrt(var)


def group_average_std(std: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    out = np.array(std, dtype=np.float64)
    for g in feature_groups(skeleton):
        out[g] = out[g].mean()
    return out


def mean_std(motions: Iterable[np.ndarray], skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(Mean, Std, warnings)`` in float32. A group whose std is zero (a constant feature) gets
    std 1 so normalising never divides by zero; the warning says which."""
    acc = RunningStats(skeleton.feature_dim)
    for m in motions:
        acc.add(m)
    mean, std = acc.mean_std()
    std = group_average_std(std, skeleton)
    warnings = []
    names = ["root_rot_vel", "root_lin_vel", "root_height", "ric", "rot", "local_vel", "contacts"]
    for name, g in zip(names, feature_groups(skeleton), strict=True):
        if not np.all(std[g] > 1e-8):
            std[g] = 1.0
            warnings.append(f"feature group {name} is constant over the data; its Std is set to 1")
    return mean.astype(np.float32), std.astype(np.float32), warnings
