"""Jitter removal that keeps the controls: a Whittaker smoother with held entries.

The few-step sampler's joints carry frame-to-frame jitter that real motion does not: on 16
test motions (Motion Optimization off) the jerk was 1.9x the real motions', yet after a
Gaussian of σ = 0.7 frames both came to the same value (0.0078 and 0.0073 m/frame³), so the
excess sits in the highest frequencies. A plain low-pass would also move the trajectory points
and keyframes the user gave; this one solves, per joint coordinate,

    min_x  Σ_t w_t (x_t − y_t)² + λ Σ_t (Δ³x)_t²,

with ``w_t = 1`` on free entries and :data:`HELD_WEIGHT` on held ones (a controlled pelvis
frame, a keyframe's joints): the held entries stay where they are (to well under a
millimetre), the jerk is spread over the free frames around them, and a constant-acceleration
motion passes unchanged (its third difference is 0). The system is banded (seven
diagonals): one solve per joint, its three axes together, about 6 ms for a 196-frame motion.
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: The default strength λ (``ikmo generate --smoothing``), picked on the validation split (24
#: motions, the default schedule): the jerk of the finished motions went from 2.45x the real
#: motions' to 1.61x at λ = 1 (1.55x at 3, 1.49x at 10) with the skating ratio unchanged at λ = 1
#: (0.1237 → 0.1237; +0.003 at 3, +0.005 at 10); docs/benchmarks.md has the test protocol's numbers.
SMOOTHING = 1.0
#: The data weight of a held entry relative to a free one: large enough that it moves under
#: a micrometre for any strength used here, small enough to keep the banded system well
#: conditioned in float64.
HELD_WEIGHT = 1e8
#: Third-difference stencil.
_D3 = np.array([-1.0, 3.0, -3.0, 1.0])


@functools.lru_cache(maxsize=64)
def _penalty_bands(frames: int) -> np.ndarray:
    """``DᵀD`` of the third-difference operator on ``frames`` samples, in the
    ``solve_banded((3, 3), ...)`` layout ``[7, frames]`` (entry ``(i, j)`` at ``[3 + i − j, j]``):
    row ``r`` of D adds ``D3[a]·D3[b]`` at ``(r + a, r + b)``."""
    bands = np.zeros((7, frames))
    rows = frames - 3
    for a in range(4):
        for b in range(4):
            bands[3 + a - b, b : b + rows] += _D3[a] * _D3[b]
    bands.setflags(write=False)
    return bands


def check_strength(strength: float, where: str = "smoothing") -> float:
    """``strength`` as a float when it is a finite λ ≥ 0; a ValueError naming ``where`` otherwise."""
    strength = float(strength)
    if not (math.isfinite(strength) and strength >= 0):
        raise ValueError(f"{where}: expected a finite strength λ >= 0 (0: off), got {strength}")
    return strength


def whittaker(values: np.ndarray, weights: np.ndarray, strength: float) -> np.ndarray:
    """``[T, C]`` float64: each column of ``values [T, C]`` smoothed along ``T``, minimising
    ``Σ_t w_t (x_t − y_t)² + λ Σ_t (Δ³x)_t²`` with the data weights ``weights``: ``[T]``, shared
    by the columns (one banded solve for all of them), or ``[T, C]``. :data:`HELD_WEIGHT` holds
    an entry, 1 lets it move freely, values between pull it back partly. ``strength`` > 0 and
    ``T`` >= 4 (the callers check)."""
    from scipy.linalg import solve_banded  # here, so the CLIs that read SMOOTHING start fast

    values = np.asarray(values, np.float64)
    weights = np.asarray(weights, np.float64)
    penalty = strength * _penalty_bands(values.shape[0])

    def solve(w: np.ndarray, y: np.ndarray) -> np.ndarray:
        bands = penalty.copy()
        bands[3] += w
        return solve_banded((3, 3), bands, w[:, None] * y, check_finite=False)

    if weights.ndim == 1:
        return solve(weights, values)
    return np.concatenate([solve(weights[:, c], values[:, c : c + 1]) for c in range(values.shape[1])], axis=1)


def smooth_keeping_side(values: np.ndarray, weights: np.ndarray, strength: float, line: float, rounds: int = 4) -> np.ndarray:
    """``[T]`` float64: ``values [T]`` smoothed as :func:`whittaker` does, except that a frame the
    smoothing would carry across ``line`` (from below to above or back) is held where it was
    and the rest solved again (up to ``rounds`` times). For a foot's height about the ground
    line: the smoother changes how a foot moves, not on which frames it is on the ground.
    Smoothing the toe's height freely carried lifted frames under 5 cm, and each such frame of
    a moving foot counts as skating (on the validation split the skating ratio went from 0.124
    to 0.155; with the sides kept, 0.131)."""
    values = np.asarray(values, np.float64)
    weights = np.array(weights, np.float64, copy=True)
    below = values < line
    for _ in range(rounds):
        out = whittaker(values[:, None], weights, strength)[:, 0]
        crossed = ((out < line) != below) & (weights < HELD_WEIGHT)
        if not crossed.any():
            break
        weights[crossed] = HELD_WEIGHT
    return out


def smooth_held(values: np.ndarray, held: np.ndarray | None, strength: float) -> np.ndarray:
    """``values [T, N, ...]`` smoothed along ``T`` with ``strength`` λ (0: unchanged); the
    entries where ``held [T, N]`` is true stay put. Motions under 4 frames are returned as
    they are (no third difference)."""
    strength = check_strength(strength, "smoothing strength")
    values = np.asarray(values)
    frames = values.shape[0]
    if strength == 0 or frames < 4:
        return values.copy()
    flat = values.reshape(frames, values.shape[1], -1).astype(np.float64)
    held = np.zeros(flat.shape[:2], bool) if held is None else np.asarray(held, bool)
    if held.shape != flat.shape[:2]:
        raise ValueError(f"held: expected {list(flat.shape[:2])} (frames, entries), got {list(held.shape)}")
    out = np.empty_like(flat)
    for n in range(flat.shape[1]):
        out[:, n] = whittaker(flat[:, n], np.where(held[:, n], HELD_WEIGHT, 1.0), strength)
    return out.reshape(values.shape).astype(values.dtype)


__all__ = ["HELD_WEIGHT", "SMOOTHING", "check_strength", "smooth_held", "smooth_keeping_side", "whittaker"]
