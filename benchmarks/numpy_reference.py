"""Straightforward numpy versions of the OmniControl evaluation loops, the baseline the
Rust metrics are measured against (written from the protocol's definition)."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d


def skating_ratio(joints: np.ndarray, fps: float = 20.0) -> np.ndarray:
    """GMD/OmniControl foot skating on ``[B, T, 22, 3]`` joints (feet 10, 11)."""
    feet = joints[:, :, [10, 11]].transpose(0, 2, 3, 1)  # [B, 2, 3, T]
    vel = np.linalg.norm(feet[:, :, [0, 2], 1:] - feet[:, :, [0, 2], :-1], axis=2) * fps
    vel_avg = uniform_filter1d(vel, axis=-1, size=5, mode="constant", origin=0)
    height = feet[:, :, 1, :]
    contact = np.logical_and(height[:, :, :-1] < 0.05, height[:, :, 1:] < 0.05)
    skating = np.logical_and(np.logical_and(contact, vel > 0.5), vel_avg > 0.5)
    skating = np.logical_or(skating[:, 0], skating[:, 1])
    return skating.sum(axis=1) / skating.shape[1]


def control_rows(joints: np.ndarray, hint: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-sequence loop of OmniControl's ``control_l2`` + ``calculate_trajectory_error``."""
    rows = []
    for motion, h, m in zip(joints, hint, mask, strict=True):
        m = m[..., None] if m.ndim == 2 else m
        err = np.linalg.norm((motion - h) * m, axis=-1)
        mean_err = err.sum() / m.sum()
        err, flat_mask = err.reshape(-1), m.reshape(-1).astype(bool)
        rows.append(
            [
                1.0 - float((err[flat_mask] <= 0.2).all()),
                1.0 - float((err[flat_mask] <= 0.5).all()),
                (err[flat_mask] > 0.2).sum() / flat_mask.sum(),
                (err[flat_mask] > 0.5).sum() / flat_mask.sum(),
                mean_err,
            ]
        )
    return np.array(rows)
